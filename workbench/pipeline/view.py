"""``view``: simulation and derived logs as rerun recordings (``.rrd``, native or web viewer).

One recording per simulation, all under the application id ``misbehaviour-workbench`` and with
a stable recording id per simulation name. ``save`` writes one ``.rrd`` file per simulation (the
rerun 0.41 viewer loads files through its catalog, which shows only one recording of a file that
holds several); ``spawn`` and ``serve`` stream them to a viewer bound to 127.0.0.1.

Thresholds come from an evaluation results folder (``thresholds.parquet``, chosen as the online
monitor chooses) or, without one, are fitted on the fly on the nominal logs given, per
benchmark, exactly as calibration does (one-second ``max`` windows and the Gamma fit:
:func:`workbench.evaluation.calibration.fit_nominal_thresholds`).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.errors import ConfigError, SettingError
from workbench.io import channels
from workbench.io.atomic import atomic_path
from workbench.io.derived import sidecar_source
from workbench.io.frame_table import FrameTable, read_frame_table, read_monitor_states
from workbench.io.mcap_log import LogReader
from workbench.progress import progress_bar
from workbench.viz.timeline import Threshold, ViewConfig, recorded_thresholds

if TYPE_CHECKING:
    from workbench.viz.viewer import ViewerProcess


ALIGNMENTS = ("distance", "time")
"""Timelines the two runs of ``view --pair`` can line up on."""


@dataclass(frozen=True)
class ViewRequest:
    """Options of ``workbench view``.

    Attributes:
        logs: simulation or derived logs (``.mcap``), one recording each.
        mode: ``save`` (write ``.rrd`` files), ``spawn`` (native viewer) or ``serve`` (web viewer).
        out: ``save`` only: the ``.rrd`` file of a single log, or a folder that gets one
            ``<simulation>.rrd`` per log; ``None`` writes ``LOG.rrd`` beside each log.
        results: an evaluation results folder with ``thresholds.parquet``; ``None`` fits the
            thresholds on the nominal logs among ``logs``.
        protocol: which protocol's thresholds to take when the table holds several
            (default: the corrected one).
        config: confidence, detection windows, road half-width default, attention opacity.
        grpc_port, web_port: viewer ports (default: free ones), ``spawn``/``serve`` only.
        scorers: show only these scorer labels (their scores and attention maps); ``None``
            shows every ``/uncertainty/*`` and ``/attention/*`` channel.
        pair: two logs of the same spec (a fail-safe study's baseline and fail-safe runs, two
            drivers) as one recording, side by side on one timeline.
        align: ``pair`` only: the timeline they line up on, ``distance`` (distance driven, from
            ``/vehicle/speed``) or ``time``.
    """

    logs: tuple[Path, ...]
    mode: str = "save"
    out: Path | None = None
    results: Path | None = None
    protocol: str | None = None
    config: ViewConfig = field(default_factory=ViewConfig)
    grpc_port: int | None = None
    web_port: int | None = None
    scorers: tuple[str, ...] | None = None
    pair: bool = False
    align: str = "distance"

    def __post_init__(self) -> None:
        from workbench.viz.viewer import MODES

        if not self.logs:
            raise ConfigError("view: give at least one .mcap log")
        if self.pair and len(self.logs) != 2:
            raise SettingError(
                "pair", f"view {{pair}}: give exactly two logs, got {len(self.logs)}"
            )
        if self.align not in ALIGNMENTS:
            raise SettingError(
                "align",
                f"view: {{align}} must be one of {', '.join(ALIGNMENTS)}, got '{self.align}'",
            )
        if self.mode not in MODES:
            raise SettingError(
                "mode", f"view: mode must be one of {', '.join(MODES)}, got '{self.mode}'"
            )
        if self.mode == "save":
            if (
                self.out is not None
                and self.out.suffix == ".rrd"
                and len(self.logs) > 1
                and not self.pair
            ):
                raise SettingError(
                    "out",
                    f"view: {len(self.logs)} logs make one .rrd each; "
                    f"{{out}} takes a folder, got '{self.out}'",
                )
            if self.out is not None and self.out.suffix and self.out.suffix != ".rrd":
                raise SettingError(
                    "out", f"view: {{out}} takes an .rrd file or a folder, got '{self.out}'"
                )
        elif self.out is not None:
            raise SettingError(("out", "mode"), "view: {out} goes with mode save only")
        if self.results is not None and not (self.results / "thresholds.parquet").is_file():
            raise SettingError(
                "results",
                f"view: {{results}} {self.results}: no thresholds.parquet in it "
                "(run `workbench evaluate` first)",
            )


@dataclass(frozen=True)
class RecordingSummary:
    """What was logged for one simulation."""

    path: Path
    name: str
    role: str
    benchmark: str
    frames: int
    images: int
    attention_images: dict[str, int]
    failures: int | None  # None: the log has no off-track channel (failures unknown)
    alarm_starts: dict[str, int]
    thresholds: dict[str, Threshold]
    half_width_m: float
    half_width_source: str


@dataclass(frozen=True)
class ViewResult:
    """What ``view`` did: one summary per recording, where they went, how long it took."""

    recordings: list[RecordingSummary]
    mode: str
    outputs: list[Path] = field(default_factory=list)  # save: one .rrd per recording, in order
    url: str | None = None
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    viewer: ViewerProcess | None = None  # spawn/serve: the viewer process (serve: wait on it)


# ---------------------------------------------------------------------------------------------
# Thresholds


def thresholds_from_results(
    table: pl.DataFrame,
    labels: list[str],
    benchmark: str,
    confidence: float,
    protocol: str | None,
    source: str,
) -> dict[str, Threshold]:
    """The threshold of every scorer of one benchmark out of a ``thresholds`` table, chosen as
    the online monitor chooses (:func:`workbench.evaluation.calibration.calibrated_threshold`).

    A scorer the table does not calibrate for this benchmark gets none (the viewer shows its
    score without a line); other ambiguities (several models or aggregations) are errors.
    """
    from workbench.evaluation.calibration import calibrated_threshold

    result = {}
    for label in labels:
        rows = table.filter((pl.col("scorer") == label) & (pl.col("benchmark") == benchmark))
        if rows.height == 0:
            continue
        found = calibrated_threshold(
            table, label, confidence, benchmark=benchmark, protocol=protocol, where=source
        )
        described = source + (f", protocol {found.protocol}" if found.protocol else "")
        result[label] = Threshold(found.value, described)
    return result


def _fitted(
    nominal: list[FrameTable], labels: list[str], confidence: float
) -> dict[str, Threshold]:
    """The lines of the thresholds fitted on nominal frame tables of one benchmark
    (:func:`workbench.evaluation.calibration.fit_nominal_thresholds`)."""
    from workbench.evaluation.calibration import fit_nominal_thresholds

    runs = [(t.simulation.name, t.df) for t in nominal]
    benchmark = nominal[0].simulation.benchmark
    fits = fit_nominal_thresholds(runs, labels, confidence, benchmark=benchmark)
    about = "Gamma fit on {} nominal log(s), {} one-second max windows"
    return {k: Threshold(f.threshold, about.format(f.runs, f.windows)) for k, f in fits.items()}


def resolve_thresholds(
    tables: list[FrameTable], request: ViewRequest
) -> tuple[list[dict[str, Threshold]], list[str]]:
    """Thresholds for each table (same order) and notes for the user about what is missing."""
    confidence = request.config.confidence
    notes: list[str] = []
    if request.results is not None:
        from workbench.io.tables import load_thresholds

        table = load_thresholds(request.results)
        source = f"{request.results / 'thresholds.parquet'}"
        per_table = [
            thresholds_from_results(
                table, t.score_labels, t.simulation.benchmark, confidence, request.protocol, source
            )
            for t in tables
        ]
    else:
        by_benchmark: dict[str, dict[str, Threshold]] = {}
        for benchmark in sorted({t.simulation.benchmark for t in tables}):
            group = [t for t in tables if t.simulation.benchmark == benchmark]
            nominal = [t for t in group if t.simulation.role == "nominal"]
            labels = sorted({label for t in group for label in t.score_labels})
            if not labels:
                continue
            if not nominal:
                if not any(recorded_thresholds(t) for t in group):
                    notes.append(
                        f"no thresholds for benchmark '{benchmark}': "
                        "give --results DIR or its nominal logs"
                    )
                by_benchmark[benchmark] = {}
                continue
            by_benchmark[benchmark] = _fitted(nominal, labels, confidence)
        # A monitored run carries the threshold its online monitor used: the line to draw when
        # nothing calibrates its benchmark here (the fail-safe study's runs, viewed as a pair).
        per_table = [
            {**recorded_thresholds(t), **by_benchmark.get(t.simulation.benchmark, {})}
            for t in tables
        ]
    for t, found in zip(tables, per_table, strict=True):
        missing = [label for label in t.score_labels if label not in found]
        if missing and request.results is not None:
            notes.append(
                f"{t.simulation.name}: no threshold in {request.results} for {', '.join(missing)} "
                f"(benchmark '{t.simulation.benchmark}')"
            )
    return per_table, notes


# ---------------------------------------------------------------------------------------------
# Recording


def _check_viewable(path: Path, log: LogReader) -> None:
    """A scores-only sidecar has no camera: say so, and what to view instead."""
    source = sidecar_source(path, log=log)
    if source:
        raise SettingError(
            "scores_only",
            f"view: {path} has no camera frames: it is a scores-only sidecar of {source}; "
            "view a full derived log (`workbench score` without {scores_only})",
        )


def _attention_labels(log: LogReader, selected: tuple[str, ...] | None = None) -> list[str]:
    labels = [
        t[len(channels.ATTENTION_PREFIX) :]
        for t in log.topics()
        if t.startswith(channels.ATTENTION_PREFIX)
    ]
    return [label for label in labels if selected is None or label in selected]


def _select_scorers(tables: list[FrameTable], selected: tuple[str, ...]) -> list[FrameTable]:
    """The tables with only the score columns of ``selected`` labels (each must exist somewhere)."""
    present = sorted({label for t in tables for label in t.score_labels})
    unknown = [label for label in selected if label not in present]
    if unknown:
        raise SettingError(
            "scorers",
            f"view: {{scorers}} {', '.join(unknown)}: not in the logs given "
            f"(scorers present: {', '.join(present) or 'none'})",
        )
    result = []
    for table in tables:
        drop = [
            c
            for c in table.df.columns
            for label in table.score_labels
            if label not in selected
            and (
                c == channels.score_column(label)
                or c.startswith(channels.score_column(label) + ":")
            )
        ]
        result.append(replace(table, df=table.df.drop(drop)))
    return result


def _counted(batches: Iterator[Any], advance: Any) -> Iterator[tuple[np.ndarray, list[bytes]]]:
    for batch in batches:
        yield batch.t_ns, batch.jpeg
        advance(len(batch.jpeg))


def _log_one(
    rec: Any,
    path: Path,
    log: LogReader,
    table: FrameTable,
    attention: list[str],
    thresholds: dict[str, Threshold],
    config: ViewConfig,
    advance: Any,
) -> RecordingSummary:
    """Log one run (``path``: its open ``log``, read table and ``attention`` labels) into
    ``rec``."""
    from workbench.viz.recording import ImageStream, SimulationView, log_simulation

    attention_topics = [channels.ATTENTION_PREFIX + label for label in attention]
    view = SimulationView(
        table=table,
        camera=ImageStream(_counted(log.iter_camera(config.batch_frames), advance)),
        attention={
            topic[len(channels.ATTENTION_PREFIX) :]: ImageStream(
                (b.t_ns, b.jpeg) for b in log.iter_camera(config.batch_frames, topic=topic)
            )
            for topic in attention_topics
        },
        thresholds=thresholds,
        monitor_states=read_monitor_states(path, table.n_frames, log=log),
    )
    logged = log_simulation(rec, view, config)
    info = table.simulation
    return RecordingSummary(
        path=path,
        name=info.name,
        role=info.role,
        benchmark=info.benchmark,
        frames=logged.frames,
        images=logged.images,
        attention_images=logged.attention_images,
        failures=logged.onsets if table.has_off_track else None,
        alarm_starts=logged.alarm_starts,
        thresholds=thresholds,
        half_width_m=logged.half_width_m,
        half_width_source=logged.half_width_source,
    )


def view(request: ViewRequest, *, quiet: bool = False) -> ViewResult:
    """Build one recording per log and send them where ``request.mode`` says.

    Returns at once; with ``serve`` the web viewer keeps running in ``result.viewer`` (the CLI
    waits on it until Ctrl-C), with ``spawn`` the native viewer lives on by itself.

    Args:
        request: logs, mode and options.
        quiet: no progress bar.
    """

    started = time.perf_counter()
    paths = [Path(p) for p in request.logs]
    with ExitStack() as stack:  # each log opened once, read for its table, then its frames
        logs = []
        for path in paths:
            logs.append(stack.enter_context(LogReader(path)))
            _check_viewable(path, logs[-1])
        return _view_logs(request, paths, logs, started, quiet)


def _view_logs(
    request: ViewRequest, paths: list[Path], logs: list[LogReader], started: float, quiet: bool
) -> ViewResult:
    """:func:`view` of the open ``logs`` (of ``paths``)."""
    from workbench.viz.recording import new_stream
    from workbench.viz.viewer import start_viewer

    tables = [read_frame_table(p, log=log) for p, log in zip(paths, logs, strict=True)]
    attention = [_attention_labels(log, request.scorers) for log in logs]
    if request.scorers is not None:
        tables = _select_scorers(tables, request.scorers)
    names = [t.simulation.name for t in tables]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates and not request.pair:
        raise SettingError(
            "pair",
            f"view: several logs hold the same simulation name ({', '.join(duplicates)}); "
            "one recording per simulation (or two of one spec side by side: {pair})",
        )
    per_table, notes = resolve_thresholds(tables, request)
    plans = _plan_recordings(request, paths, tables, attention)
    viewer = (
        start_viewer(request.mode, grpc_port=request.grpc_port, web_port=request.web_port)
        if request.mode != "save"
        else None
    )
    summaries: list[RecordingSummary] = []
    with progress_bar(sum(t.n_frames for t in tables), "view", quiet=quiet) as advance:
        for plan in plans:
            rec = new_stream(plan.name)
            with _connected(rec, viewer, plan.output, plan.blueprint):
                for i, sink in plan.runs:
                    summaries.append(
                        _log_one(
                            sink(rec),
                            paths[i],
                            logs[i],
                            tables[i],
                            attention[i],
                            per_table[i],
                            request.config,
                            advance,
                        )
                    )
    return ViewResult(
        recordings=summaries,
        mode=request.mode,
        outputs=[plan.output for plan in plans] if viewer is None else [],
        url=(viewer.web_url or viewer.grpc_url) if viewer is not None else None,
        seconds=time.perf_counter() - started,
        notes=notes,
        viewer=viewer,
    )


@dataclass(frozen=True)
class _RecordingPlan:
    """One recording to make: its name, file (``save``), layout, and the runs logged into it as
    ``(index of the log, how to wrap the stream for it)``."""

    name: str
    output: Path
    blueprint: Any
    runs: list[tuple[int, Callable[[Any], Any]]]


def _plan_recordings(
    request: ViewRequest,
    paths: list[Path],
    tables: list[FrameTable],
    attention: list[list[str]],
) -> list[_RecordingPlan]:
    """One recording per log, or with ``pair`` one recording holding both, each run under its
    own entity root (:func:`workbench.viz.pair.pair_layout`)."""
    from workbench.viz.pair import pair_layout
    from workbench.viz.recording import build_blueprint

    labels = sorted({label for t in tables for label in t.score_labels})
    if not request.pair:
        blueprint = build_blueprint(labels, sorted({x for run in attention for x in run}))
        return [
            _RecordingPlan(t.simulation.name, _output_path(request, p, t.simulation.name),
                           blueprint, [(i, lambda rec: rec)])
            for i, (p, t) in enumerate(zip(paths, tables, strict=True))
        ]  # fmt: skip
    try:
        layout = pair_layout(tables, [p.parent.name for p in paths], labels, request.align)
    except ConfigError as error:
        raise SettingError(
            ("pair", "align"), f"view {{pair}}: {error}; use {{align}} time"
        ) from None
    output = _output_path(request, paths[0], "--".join(r for r, _t in layout.sides), ".pair.rrd")
    return [_RecordingPlan(layout.name, output, layout.blueprint, list(enumerate(layout.sinks)))]


@contextmanager
def _connected(
    rec: Any, viewer: ViewerProcess | None, output: Path, blueprint: Any
) -> Iterator[None]:
    """``rec`` connected to the viewer, or saved to ``output`` (complete or not at all), for the
    block; flushed and disconnected after it."""
    if viewer is None:
        with atomic_path(output) as tmp:
            rec.save(tmp, default_blueprint=blueprint)
            yield
            rec.flush()
            rec.disconnect()
    else:
        rec.connect_grpc(viewer.grpc_url, default_blueprint=blueprint)
        yield
        rec.flush()
        rec.disconnect()


def _output_path(request: ViewRequest, log: Path, name: str, suffix: str = ".rrd") -> Path:
    """Where ``save`` writes the recording of ``log``: beside it, the given file, or
    ``<folder>/<simulation name>.rrd`` (``suffix`` ``.pair.rrd`` for a pair)."""
    if request.out is None:
        return log.with_suffix(suffix)
    if request.out.suffix == ".rrd":
        return request.out
    return request.out / (re.sub(r"[^A-Za-z0-9_.+=:-]", "_", name) + suffix)
