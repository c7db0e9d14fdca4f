"""`workbench score`: run scorers over logs and write derived logs.

For every input ``LOG.mcap`` the derived log ``OUT/LOG.mcap`` holds every source message copied
byte for byte, one ``/uncertainty/<label>`` channel per scorer output (ThirdEye optionally also
``/attention/<label>`` PNG images), a ``scorer:<label>`` metadata record per channel (config,
model hashes, source hash) and a ``source`` record. ``--scores-only`` writes ``OUT/LOG.scores.mcap``
instead: the simulation record, the source reference and the uncertainty channels, no camera.
The merge itself is :func:`workbench.io.derived.write_derived_log`; this module plans, runs the
scorers (one task per log and scorer, on the chosen executor), writes and reports progress.

Resume: a scorer whose channels the existing output already holds with the same configuration,
model hashes and source hash is not run again; channels of other scorers in that output are
kept. ``force`` recomputes everything requested.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench import __version__
from workbench.errors import (
    ConfigError,
    LogFormatError,
    OutputError,
    SettingError,
    WorkbenchError,
    link_loop,
    no_such,
)
from workbench.io import channels
from workbench.io.atomic import locked, sha256_file
from workbench.io.derived import ScoreChannel, read_scorer_records, write_derived_log
from workbench.progress import progress_bar
from workbench.resources import portable_model_name
from workbench.scoring.registry import ScorerSpec

SIDECAR_SUFFIX = ".scores.mcap"
STATISTICS = ("mean", "variance", "std")  # per-frame fields written beside each score


@dataclass(frozen=True)
class ScoreOptions:
    """How ``score_logs`` runs.

    Attributes:
        out_dir: folder of the derived logs (never the folder of an input with the same name).
        force: recompute scorers whose results are already in the output.
        scores_only: write the small ``.scores.mcap`` sidecar instead of a full derived log.
        batch_size: frames decoded and scored at once.
        executor: ``local``, ``processes`` or ``ray``.
        address: Ray cluster address (None = a local Ray instance).
        jobs: with ``processes``, the worker processes (None: the CPU count).
        root: resolve relative model paths under this folder only (None: shipped models from
            the package data, other paths from the current folder; see workbench.resources).
    """

    out_dir: Path
    force: bool = False
    scores_only: bool = False
    batch_size: int = 64
    executor: str = "local"
    address: str | None = None
    jobs: int | None = None
    root: Path | None = None

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise SettingError("batch_size", f"{{batch_size}} must be >= 1, got {self.batch_size}")


@dataclass
class ScorerRun:
    """The result of one (log, scorer) task: what goes into the derived log."""

    spec: ScorerSpec
    t_ns: np.ndarray  # (n,) camera timestamps
    # output -> {"score": (n,), "mean": (n,), ..., "n_samples": int}
    outputs: dict[str, dict[str, Any]]
    images: dict[str, list[bytes]]  # output -> n PNG attention maps (ThirdEye with maps=1)
    model_sha256: dict[str, str]
    source_sha256: str
    seconds: float


@dataclass
class LogScoreResult:
    """What ``score_logs`` did with one input."""

    source: Path
    output: Path
    n_frames: int
    computed: list[str] = field(default_factory=list)  # channel labels written now
    kept: list[str] = field(default_factory=list)  # channel labels kept from the existing output
    skipped: list[str] = field(default_factory=list)  # up to date, not recomputed
    seconds: float = 0.0

    @property
    def status(self) -> str:
        return "written" if self.computed else "up to date"


def model_hashes(spec: ScorerSpec, root: Path | None) -> dict[str, str]:
    """Model file (``sample:NAME`` for a shipped one, else relative where possible) -> sha256."""
    return {portable_model_name(path, root): sha256_file(path) for path in spec.model_paths(root)}


def scorer_record(
    spec: ScorerSpec, output: str, model_sha256: dict[str, str], source_sha256: str
) -> dict[str, Any]:
    """The ``scorer:<label>`` metadata record of one output channel."""
    config = spec.config_dict()
    if len(spec.outputs) > 1:
        config["output"] = output
    return {
        "label": spec.output_labels()[output],
        "scorer": spec.name,
        "config": config,
        "model_sha256": model_sha256,
        "source_sha256": source_sha256,
        "workbench_version": __version__,
    }


def run_scorer(
    log_path: str,
    spec: ScorerSpec,
    batch_size: int,
    root: str | None,
    source_sha256: str,
    progress: Callable[[int], None] | None = None,
) -> ScorerRun:
    """Score every camera frame of one log with one scorer (the unit of work of an executor).

    Raises:
        MissingChannelError: the log has no ``/camera/front``.
        LogFormatError: a frame is not a decodable image (names the frame).
        ModelError: a model file is missing or of the wrong architecture.
    """
    from workbench.io.derived import encode_attention_map
    from workbench.io.mcap_log import LogReader

    started = time.perf_counter()
    root_path = None if root is None else Path(root)
    hashes = model_hashes(spec, root_path)
    scorer = spec.build(root_path)
    scorer.reset()
    times: list[np.ndarray] = []
    parts: dict[str, list[Any]] = {o: [] for o in spec.outputs}
    images: dict[str, list[bytes]] = {}
    like: tuple[int, tuple[int, ...]] | None = None  # the log's first frame, for its size
    with LogReader(log_path) as log:
        for batch in log.iter_camera(batch_size=batch_size):
            frames = batch.decode(f"{log_path}: {channels.CAMERA}", like)
            like = like or (int(batch.frame[0]), frames.shape[1:])
            results = scorer.score(frames)
            for output in spec.outputs:
                result = results[output]
                bad = np.flatnonzero(~np.isfinite(result.score) | (result.score < 0))
                if bad.size:
                    frame = int(batch.frame[bad[0]])
                    raise WorkbenchError(
                        f"{log_path}: scorer '{spec.label}' gave frame {frame} the score "
                        f"{result.score[bad[0]]}; expected a finite, non-negative number"
                    )
                parts[output].append(result)
                if result.maps is not None:
                    pngs = images.setdefault(output, [])
                    pngs.extend(encode_attention_map(m) for m in result.maps)
            times.append(batch.t_ns)
            if progress is not None:
                progress(len(frames))
    from workbench.scoring.base import FrameScores

    outputs: dict[str, dict[str, Any]] = {}
    for output, results in parts.items():
        joined = FrameScores.concat(results)
        outputs[output] = {"score": joined.score, **joined.fields(), "n_samples": joined.n_samples}
    return ScorerRun(
        spec=spec,
        t_ns=np.concatenate(times) if times else np.zeros(0, np.int64),
        outputs=outputs,
        images=images,
        model_sha256=hashes,
        source_sha256=source_sha256,
        seconds=time.perf_counter() - started,
    )


# ---------------------------------------------------------------------------------------------
# Planning: what to compute for each input


@dataclass
class _Plan:
    source: Path
    output: Path
    source_sha256: str
    n_frames: int
    compute: list[ScorerSpec]
    skipped: list[str]
    kept: list[str]  # labels the existing output holds that this run does not recompute


def output_path(source: Path, options: ScoreOptions) -> Path:
    name = source.stem + SIDECAR_SUFFIX if options.scores_only else source.name
    return Path(options.out_dir) / name


def _same_run(found: dict[str, Any] | None, expected: dict[str, Any]) -> bool:
    """Same scorer, configuration, model files and source (the workbench version may differ)."""
    keys = ("label", "scorer", "config", "model_sha256", "source_sha256")
    return found is not None and all(found.get(k) == expected[k] for k in keys)


def _plan(
    source: Path,
    specs: Sequence[ScorerSpec],
    hashes: dict[str, dict[str, str]],
    options: ScoreOptions,
) -> _Plan:
    from workbench.io.mcap_log import LogReader

    # resolve() of a path through a symbolic link loop raises a bare RuntimeError
    if link_loop(source) is not None:
        raise LogFormatError(no_such(source))
    if link_loop(output_path(source, options)) is not None:
        raise OutputError(no_such(output_path(source, options), "file to write"))
    source = source.resolve()
    output = output_path(source, options).resolve()
    if output == source:
        raise SettingError(
            "out_dir",
            f"{source}: the output would overwrite the input; choose another {{out_dir}} folder",
        )
    with LogReader(source) as log:
        # frames out of time order would give a derived log that no reader accepts: refuse
        # them now, naming the frame, rather than after the scoring
        n_frames = len(log.camera_times())
    source_sha = sha256_file(source)
    existing = read_scorer_records(output) if output.exists() else {}
    # an output made from another version of the source is replaced entirely
    existing = {k: v for k, v in existing.items() if v.get("source_sha256") == source_sha}
    compute: list[ScorerSpec] = []
    skipped: list[str] = []
    for spec in specs:
        labels = spec.output_labels()
        model_sha = hashes[spec.label]
        up_to_date = not options.force and all(
            _same_run(existing.get(label), scorer_record(spec, name, model_sha, source_sha))
            for name, label in labels.items()
        )
        if up_to_date:
            skipped.extend(labels.values())
        else:
            compute.append(spec)
    requested = {label for spec in specs for label in spec.output_labels().values()}
    kept = [label for label in existing if label not in requested or label in skipped]
    return _Plan(source, output, source_sha, n_frames, compute, skipped, sorted(kept))


# ---------------------------------------------------------------------------------------------
# Writing


def score_channels(run: ScorerRun) -> list[ScoreChannel]:
    """The channels of one scorer run, one per output, with their metadata records."""
    labels = run.spec.output_labels()
    result = []
    for output in run.spec.outputs:
        values = run.outputs[output]
        result.append(
            ScoreChannel(
                label=labels[output],
                t_ns=run.t_ns,
                score=values["score"],
                record=scorer_record(run.spec, output, run.model_sha256, run.source_sha256),
                fields={k: values[k] for k in STATISTICS if values.get(k) is not None},
                n_samples=values.get("n_samples"),
                images=run.images.get(output, []),
            )
        )
    return result


def write_output(plan: _Plan, runs: list[ScorerRun], scores_only: bool) -> list[str]:
    """Write the derived log (or sidecar) of one input atomically; returns the labels kept.

    Under the output's advisory lock, the channels to keep are taken from the output as it is
    *now*, not as it was when the run was planned: another ``score`` into the same folder may
    have added a scorer meanwhile, and its channels are merged in instead of being lost.
    """
    new = [channel for run in runs for channel in score_channels(run)]
    computed = {channel.label for channel in new}
    with locked(plan.output):
        existing = read_scorer_records(plan.output) if plan.output.exists() else {}
        kept = sorted(
            label
            for label, record in existing.items()
            if label not in computed and record.get("source_sha256") == plan.source_sha256
        )
        write_derived_log(
            plan.source,
            plan.output,
            new,
            source_sha256=plan.source_sha256,
            scores_only=scores_only,
            kept=kept,
            previous=plan.output if kept else None,
        )
    return kept


# ---------------------------------------------------------------------------------------------
# The verb


def _check_request(logs: Sequence[str | Path], specs: Sequence[ScorerSpec]) -> list[Path]:
    """The inputs as paths, or a :class:`ConfigError` when they or the scorers clash."""
    if not logs:
        raise ConfigError("no input logs given")
    if not specs:
        raise SettingError("scorer", "no {scorer} given")
    labels = [label for spec in specs for label in spec.output_labels().values()]
    duplicates = sorted({label for label in labels if labels.count(label) > 1})
    if duplicates:
        raise ConfigError(
            f"two scorers write the same channel label(s) {', '.join(duplicates)}; "
            "set label=... on one of them"
        )
    sources = [Path(p) for p in logs]
    names = [p.name for p in sources]
    clashes = sorted({n for n in names if names.count(n) > 1})
    if clashes:
        raise ConfigError(
            f"inputs with the same file name would write the same output: {', '.join(clashes)}"
        )
    return sources


def score_logs(
    logs: Sequence[str | Path],
    specs: Sequence[ScorerSpec],
    options: ScoreOptions,
    *,
    quiet: bool = True,
) -> list[LogScoreResult]:
    """Score every log with every scorer and write the derived logs.

    Args:
        logs: input simulation logs (never modified).
        specs: the scorers (see :func:`workbench.scoring.parse_scorer_spec`).
        options: output folder, resume/force, batch size, executor.
        quiet: no progress bar (the bar counts frames x scorers).

    Returns:
        One :class:`LogScoreResult` per input, in order.
    """
    from workbench.distributed import make_executor

    sources = _check_request(logs, specs)
    executor = make_executor(options.executor, options.address, options.jobs)
    started = time.perf_counter()
    hashes = {spec.label: model_hashes(spec, options.root) for spec in specs}
    plans = [_plan(source, specs, hashes, options) for source in sources]

    # Each log's output is written as soon as its last scorer is done, whichever executor runs
    # it, so an interrupted run keeps (and a rerun skips) the logs finished so far. Every task
    # goes to the executor at once, in log order; the results come back one by one (not kept
    # by the executor), so in-process only one log's results (attention maps) are held.
    total = sum(plan.n_frames * len(plan.compute) for plan in plans)
    results: dict[int, LogScoreResult] = {}
    with progress_bar(total, f"score ({executor.name})", quiet=quiet or total == 0) as advance:
        _score_plans(plans, executor, options, advance, started, results)
    return [results[k] for k in range(len(plans))]


def _score_plans(
    group: list[_Plan],
    executor: Any,
    options: ScoreOptions,
    advance: Any,
    started: float,
    results: dict[int, LogScoreResult],
) -> None:
    """Run the tasks of ``group``; write each log's output when its last task finishes and
    put its :class:`LogScoreResult` into ``results`` under the plan's index."""
    root = None if options.root is None else str(options.root)
    tasks = [
        (str(p.source), spec, options.batch_size, root, p.source_sha256)
        for p in group
        for spec in p.compute
    ]
    owner = [k for k, plan in enumerate(group) for _spec in plan.compute]
    left = [len(plan.compute) for plan in group]
    finished: dict[int, Any] = {}

    def done(k: int, runs: list[Any], kept: list[str]) -> None:
        plan = group[k]
        results[k] = LogScoreResult(
            source=plan.source,
            output=plan.output,
            n_frames=plan.n_frames,
            computed=[lab for run in runs for lab in run.spec.output_labels().values()],
            kept=[label for label in kept if label not in plan.skipped],
            skipped=plan.skipped,
            seconds=time.perf_counter() - started,
        )

    def write_when_complete(i: int, run: Any) -> None:
        finished[i] = run
        k = owner[i]
        left[k] -= 1
        if left[k] == 0:
            mine = [finished.pop(j) for j in range(len(tasks)) if owner[j] == k]
            done(k, mine, write_output(group[k], mine, options.scores_only))

    for k, plan in enumerate(group):
        if not plan.compute:
            done(k, [], plan.kept)
    weights = [group[k].n_frames for k in owner]
    executor.map(run_scorer, tasks, weights, advance, on_result=write_when_complete)
