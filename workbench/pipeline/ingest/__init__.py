"""``ingest``: turn logs recorded elsewhere into simulation logs of the workbench contract.

One recording becomes one log (:func:`ingest_udacity`); several recordings, or the recording
sessions of one CSV, become one log each in a folder (:func:`ingest_recordings`). Everything is
read and checked before anything is written, and no output replaces an input or, without
``force``, an existing file.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from workbench import defaults
from workbench.contract import ROLES, default_role, onset_frames, repeated
from workbench.errors import ConfigError, SettingError
from workbench.io import channels, udacity
from workbench.io.atomic import guard_overwrite, prepare_target
from workbench.io.images import image_format
from workbench.io.log_reader import describe_log
from workbench.io.log_writer import LogWriter
from workbench.io.metadata import SimulationInfo
from workbench.io.udacity import (
    DEFAULT_SESSION_GAP_S,
    UdacityLog,
    absolute_timestamps,
    frame_timestamps,
    read_udacity_log,
    session_starts,
)
from workbench.progress import progress_bar


@dataclass(frozen=True)
class UdacityIngestConfig:
    """Options of ``workbench ingest udacity``; None means "derive from the log".

    Attributes:
        force: replace existing output files (never an input).
        split_sessions: write each recording session of a CSV as its own log ``NAME-k``.
        session_gap_s: a forward jump of more than this between two frames starts a session.
    """

    name: str | None = None
    benchmark: str = defaults.UDACITY_BENCHMARK
    role: str | None = None
    fps: float | None = None
    skip_missing_images: bool = False
    force: bool = False
    split_sessions: bool = False
    session_gap_s: float = DEFAULT_SESSION_GAP_S

    def __post_init__(self) -> None:
        if self.role is not None and self.role not in ROLES:
            raise SettingError(
                "role", f"{{role}} must be one of {', '.join(ROLES)}, got '{self.role}'"
            )
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise SettingError("fps", f"{{fps}} must be a finite positive number, got {self.fps}")
        if not (math.isfinite(self.session_gap_s) and self.session_gap_s > 0):
            raise SettingError(
                "session_gap_s",
                "{session_gap_s} must be a finite positive number of seconds, got "
                f"{self.session_gap_s}",
            )


@dataclass(frozen=True)
class IngestResult:
    """What an ingest wrote (``failures`` is None when the CSV has no ``crashed`` column)."""

    out: Path
    frames: int
    skipped_images: int
    variant: str
    timestamp_source: str
    failures: int | None
    seconds: float
    replaced: bool = False
    first_line: int = 0  # the CSV line of the log's first frame (sessions start mid-file)
    warnings: tuple[str, ...] = ()  # e.g. a recording session whose images are all missing


@dataclass(frozen=True)
class _Planned:
    """One log to write: its rows, timestamps (ns from its first frame) and simulation record."""

    log: UdacityLog
    t_ns: list[int]
    info: SimulationInfo
    out: Path
    replaced: bool = False
    warnings: tuple[str, ...] = ()


def _simulation_info(
    log: UdacityLog, config: UdacityIngestConfig, timestamp_source: str, name: str
) -> SimulationInfo:
    first = log.first_row
    track = first.get("track_name") or first.get("sim_name") or ""
    model = first.get("self_driving_model") or first.get("model") or ""
    return SimulationInfo(
        name=name,
        benchmark=config.benchmark,
        role=config.role or default_role(name=name),
        origin="udacity-csv",
        simulator="udacity",
        track=track,
        driving_model=model,
        fps=config.fps,
        extra={
            "csv_variant": log.variant,
            "csv_header": log.header,
            "csv_file": log.csv_path.name,
            "csv_lines": [log.rows[0].line, log.rows[-1].line],
            "timestamp_source": timestamp_source,
            "skipped_images": len(log.skipped_images),
            "speed_unit": "mph (as the Udacity simulator logs it)",
        },
    )


def _with_measured_fps(info: SimulationInfo, t_ns: list[int]) -> SimulationInfo:
    if info.fps is None and len(t_ns) > 1 and t_ns[-1] > 0:
        return info.replace(fps=round((len(t_ns) - 1) / (t_ns[-1] / 1e9), 3))
    return info


def _recording_name(log: UdacityLog, config: UdacityIngestConfig) -> str:
    return config.name or log.folder.resolve().name


def _inputs(log: UdacityLog) -> list[Path]:
    return [log.csv_path, *(row.image for row in log.rows if row.image is not None)]


def _guard(plan: _Planned, inputs: list[Path], force: bool) -> _Planned:
    replaced = guard_overwrite(plan.out, inputs, force=force, describe=describe_log)
    return replace(plan, replaced=replaced)


def _write(plan: _Planned, quiet: bool) -> IngestResult:
    """Write one planned log (atomically): JPEG bytes as they are, each frame's size checked."""
    started = time.perf_counter()
    log = plan.log
    check_size = udacity.FrameSizeCheck(log)
    bar = progress_bar(len(log.rows), f"ingest {plan.info.name}", quiet=quiet)
    scalar_topics = udacity.SCALAR_TOPICS.items()
    with LogWriter(plan.out, plan.info) as writer, bar as advance:
        for row, t in zip(log.rows, plan.t_ns, strict=True):
            image = udacity.read_image(log, row)
            check_size(row, image)
            writer.image(channels.CAMERA, t, image, fmt=image_format(image))
            values = row.values  # a frame's scalar channels in one call
            writer.scalars(t, {topic: values[key] for key, topic in scalar_topics if key in values})
            if row.crashed is not None:
                writer.flag(channels.OFF_TRACK, t, row.crashed)
            advance(1)
    crashed = [row.crashed for row in log.rows]
    return IngestResult(
        out=plan.out,
        frames=len(log.rows),
        skipped_images=len(log.skipped_images),
        variant=log.variant,
        timestamp_source=plan.info.extra["timestamp_source"],
        failures=None if None in crashed else len(onset_frames(np.array(crashed))),
        seconds=time.perf_counter() - started,
        replaced=plan.replaced,
        first_line=log.rows[0].line,
        warnings=plan.warnings,
    )


def ingest_udacity(
    source: str | Path,
    out: str | Path,
    config: UdacityIngestConfig | None = None,
    *,
    quiet: bool = False,
) -> IngestResult:
    """Ingest a Udacity ``driving_log.csv`` (folder or file) into ``out`` (an ``.mcap`` log).

    JPEG bytes are copied as they are. ``crashed`` becomes ``/track/off_track``, ``cte`` becomes
    ``/track/cte`` when the variant has it. Nothing is written unless the whole log is good.

    Raises:
        SettingError: ``out`` is an input, a folder, or exists without ``config.force``;
            ``config.split_sessions`` (that writes a folder: :func:`ingest_recordings`).
        LogFormatError: a bad CSV, image or timestamp; a second recording session.
    """
    config = config or UdacityIngestConfig()
    if config.split_sessions:
        raise SettingError(
            ("split_sessions", "out"),
            "{split_sessions} writes one log per session: {out} must be a folder",
        )
    started = time.perf_counter()
    log = read_udacity_log(source, skip_missing_images=config.skip_missing_images)
    t_ns, timestamp_source = frame_timestamps(log, config.fps, config.session_gap_s)
    info = _simulation_info(log, config, timestamp_source, _recording_name(log, config))
    plan = _guard(
        _Planned(log, t_ns, _with_measured_fps(info, t_ns), Path(out)), _inputs(log), config.force
    )
    result = _write(plan, quiet)
    return _since(result, started)


def _since(result: IngestResult, started: float) -> IngestResult:
    return replace(result, seconds=time.perf_counter() - started)


def _sessions(
    log: UdacityLog, config: UdacityIngestConfig, name: str, out_dir: Path
) -> list[_Planned]:
    """One plan per recording session of ``log`` (``NAME-1``, ``NAME-2``, ...)."""
    absolute, source = absolute_timestamps(log, config.fps)
    starts = session_starts(log, absolute, source, config.session_gap_s)
    plans = []
    for k, (start, end) in enumerate(zip(starts, [*starts[1:], len(log.rows)], strict=True)):
        part = log.session(start, end)
        t_ns = [t - absolute[start] for t in absolute[start:end]]
        session_name = f"{name}-{k + 1}"
        info = _with_measured_fps(_simulation_info(part, config, source, session_name), t_ns)
        plans.append(_Planned(part, t_ns, info, out_dir / f"{session_name}.mcap"))
    for first, last in udacity.vanished_sessions(log, config.session_gap_s):
        k = max([0, *(k for k, p in enumerate(plans) if p.log.rows[0].line <= first)])
        warning = (
            f"{log.csv_path}: lines {first}-{last}: a recording session whose images are all "
            f"missing (--skip-missing-images); no log for it, its lines are counted in the "
            f"skipped images of {plans[k].info.name}"
        )
        plans[k] = replace(plans[k], warnings=(*plans[k].warnings, warning))
    return plans


def _check_images(plan: _Planned) -> None:
    """Read and check every image of a plan, as writing it will (for several logs: a bad image
    in a later one must stop the command before the first is written)."""
    check_size = udacity.FrameSizeCheck(plan.log)
    for row in plan.log.rows:
        check_size(row, udacity.read_image(plan.log, row))


def ingest_recordings(
    sources: Sequence[str | Path],
    out_dir: str | Path,
    config: UdacityIngestConfig | None = None,
    *,
    quiet: bool = False,
) -> list[IngestResult]:
    """Ingest several recordings (folders or CSVs) into ``out_dir``: ``NAME.mcap`` each, or with
    ``config.split_sessions`` ``NAME-1.mcap``, ``NAME-2.mcap``, ... per recording session
    (``NAME``: the recording's folder, or ``config.name`` for a single recording).

    Every recording is read and every output checked before the first log is written.

    Raises:
        SettingError: ``name`` with several recordings, two recordings of the same name, an
            output that is an input or exists without ``config.force``.
        LogFormatError: as :func:`ingest_udacity`.
    """
    config = config or UdacityIngestConfig()
    if not sources:
        raise ConfigError("ingest needs at least one recording (a folder or a driving_log.csv)")
    if config.name is not None and len(sources) > 1:
        raise SettingError(
            "name", "{name} names one log; several recordings are each named after their folder"
        )
    out = Path(out_dir)
    prepare_target(out, folder=True)
    plans: list[_Planned] = []
    inputs: list[Path] = []
    for source in sources:
        log = read_udacity_log(source, skip_missing_images=config.skip_missing_images)
        inputs += _inputs(log)
        name = _recording_name(log, config)
        if config.split_sessions:
            plans += _sessions(log, config, name, out)
        else:
            t_ns, timestamp_source = frame_timestamps(log, config.fps, config.session_gap_s)
            info = _simulation_info(log, config, timestamp_source, name)
            plans.append(_Planned(log, t_ns, _with_measured_fps(info, t_ns), out / f"{name}.mcap"))
    clashes = repeated([p.out.name for p in plans])
    if clashes:
        raise SettingError(
            "out_dir",
            f"recordings with the same name would write the same log: {', '.join(clashes)} "
            "(ingest them into separate {out_dir} folders)",
        )
    plans = [_guard(plan, inputs, config.force) for plan in plans]
    if len(plans) > 1:
        for plan in plans:
            _check_images(plan)
    return [_write(plan, quiet) for plan in plans]
