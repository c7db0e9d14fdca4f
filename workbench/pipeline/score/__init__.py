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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench import __version__, defaults
from workbench.contract import repeated
from workbench.errors import (
    ConfigError,
    LogFormatError,
    OutputError,
    SettingError,
    link_loop,
    no_such,
)
from workbench.io.atomic import locked, sha256_file
from workbench.io.derived import ScoreChannel, read_scorer_records, write_derived_log
from workbench.pipeline.score.task import LogTaskResult, ScorerRun, model_hashes, run_scorers
from workbench.progress import progress_bar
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
    batch_size: int = defaults.SCORE_BATCH_SIZE
    executor: str = defaults.SCORE_EXECUTOR
    address: str | None = None
    jobs: int | None = None
    root: Path | None = None

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise SettingError("batch_size", f"{{batch_size}} must be >= 1, got {self.batch_size}")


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
    # wall seconds per stage: read, decode (once per task), each scorer's label, write
    stage_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return "written" if self.computed else "up to date"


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
    from workbench.io.log_reader import LogReader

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
    duplicates = repeated(labels)
    if duplicates:
        raise ConfigError(
            f"two scorers write the same channel label(s) {', '.join(duplicates)}; "
            "set label=... on one of them"
        )
    sources = [Path(p) for p in logs]
    names = [p.name for p in sources]
    clashes = repeated(names)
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
    put its :class:`LogScoreResult` into ``results`` under the plan's index.

    In-process, one task per log runs all its scorers, so that its frames are decoded once; a
    distributed executor gets one task per (log, scorer), to run them side by side."""
    root = None if options.root is None else str(options.root)
    parts = [
        (k, chunk)
        for k, plan in enumerate(group)
        for chunk in ([[spec] for spec in plan.compute] if executor.parallel else [plan.compute])
        if chunk
    ]
    if executor.parallel:  # longest first: a long task started last would run alone at the end
        # each scorer's cost from its spec: building the scorers here would load every model
        # in this process only to read one number, and the workers load them again
        specs = {spec.label: spec for _k, chunk in parts for spec in chunk}
        cost = {label: spec.estimated_flops(options.root) for label, spec in specs.items()}
        parts.sort(key=lambda part: -group[part[0]].n_frames * cost[part[1][0].label])
    tasks = [
        (str(group[k].source), chunk, options.batch_size, root, group[k].source_sha256)
        for k, chunk in parts
    ]
    owner = [k for k, _chunk in parts]
    left = [owner.count(k) for k in range(len(group))]
    finished: dict[int, LogTaskResult] = {}

    def done(k: int, runs: list[Any], kept: list[str], stages: dict[str, float]) -> None:
        plan = group[k]
        results[k] = LogScoreResult(
            source=plan.source,
            output=plan.output,
            n_frames=plan.n_frames,
            computed=[lab for run in runs for lab in run.spec.output_labels().values()],
            kept=[label for label in kept if label not in plan.skipped],
            skipped=plan.skipped,
            seconds=time.perf_counter() - started,
            stage_seconds=stages,
        )

    def write_when_complete(i: int, task: LogTaskResult) -> None:
        finished[i] = task
        k = owner[i]
        left[k] -= 1
        if left[k] == 0:
            mine = [finished.pop(j) for j in range(len(tasks)) if owner[j] == k]
            stages = _summed([task.stage_seconds for task in mine])
            writing = time.perf_counter()
            order = [spec.label for spec in group[k].compute]  # the request's, not the tasks'
            runs = sorted(
                (run for task in mine for run in task.runs),
                key=lambda run: order.index(run.spec.label),
            )
            kept = write_output(group[k], runs, options.scores_only)
            stages["write"] = time.perf_counter() - writing
            done(k, runs, kept, stages)

    for k, plan in enumerate(group):
        if not plan.compute:
            done(k, [], plan.kept, {})
    weights = [group[k].n_frames * len(chunk) for k, chunk in parts]
    executor.map(run_scorers, tasks, weights, advance, on_result=write_when_complete)


def _summed(stages: list[dict[str, float]]) -> dict[str, float]:
    """Seconds per stage added over tasks (read and decode once per task)."""
    total: dict[str, float] = {}
    for one in stages:
        for stage, seconds in one.items():
            total[stage] = total.get(stage, 0.0) + seconds
    return total


def stage_rates(results: Sequence[LogScoreResult]) -> dict[str, float]:
    """Frames per second of each stage (``read``, ``decode``, each scorer's label, ``write``)
    over the logs of one ``score`` call; a stage that took no time is left out."""
    seconds: dict[str, float] = {}
    frames: dict[str, int] = {}
    for result in results:
        for stage, spent in result.stage_seconds.items():
            seconds[stage] = seconds.get(stage, 0.0) + spent
            frames[stage] = frames.get(stage, 0) + result.n_frames
    return {stage: frames[stage] / spent for stage, spent in seconds.items() if spent > 0}
