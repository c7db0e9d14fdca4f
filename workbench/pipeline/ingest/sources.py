"""``ingest udacity-gym | donkey | ros2``: recordings of other tools as simulation logs.

Each reader (:mod:`workbench.io.udacity_gym`, :mod:`workbench.io.donkey`,
:mod:`workbench.io.ros2`) converts its source into a :class:`~workbench.io.recording.Recording`;
this module writes it with the guarantees of ``ingest udacity``: everything read and checked
before anything is written, outputs atomic, never an input replaced, an existing output only with
``force``, one log per session with ``split_sessions``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from workbench import defaults
from workbench.contract import ROLES, default_role, onset_frames
from workbench.errors import LogFormatError, SettingError
from workbench.io import channels
from workbench.io.atomic import guard_overwrite, prepare_target
from workbench.io.images import image_format
from workbench.io.log_reader import describe_log
from workbench.io.log_writer import LogWriter
from workbench.io.metadata import SimulationInfo
from workbench.io.recording import (
    SCALAR_TOPICS,
    FrameSizes,
    RecordedFrame,
    Recording,
    check_increasing,
)
from workbench.io.udacity import DEFAULT_SESSION_GAP_S
from workbench.progress import progress_bar

if TYPE_CHECKING:
    from workbench.io.ros2 import TopicMap

Sessions = Callable[[Recording], list[int]]
"""Where a recording's sessions start (frame indices, the first 0)."""


@dataclass(frozen=True)
class SourceIngestConfig:
    """Options shared by the foreign formats; None means "derive from the recording".

    Attributes:
        split_sessions: write each session as its own log ``NAME-k`` in an ``--out`` folder.
        session_gap_s: udacity-gym: a forward jump of more than this starts a session.
        off_track_cte: where the source has a CTE and no off-track flag: off track while
            ``|cte|`` exceeds this many metres (None: no off-track channel).
    """

    name: str | None = None
    benchmark: str = defaults.INGESTED_BENCHMARK
    role: str | None = None
    force: bool = False
    split_sessions: bool = False
    session_gap_s: float = DEFAULT_SESSION_GAP_S
    off_track_cte: float | None = None

    def __post_init__(self) -> None:
        if self.role is not None and self.role not in ROLES:
            raise SettingError(
                "role", f"{{role}} must be one of {', '.join(ROLES)}, got '{self.role}'"
            )
        if not (math.isfinite(self.session_gap_s) and self.session_gap_s > 0):
            raise SettingError(
                "session_gap_s",
                "{session_gap_s} must be a finite positive number of seconds, got "
                f"{self.session_gap_s}",
            )
        if self.off_track_cte is not None and not (
            math.isfinite(self.off_track_cte) and self.off_track_cte > 0
        ):
            raise SettingError(
                "off_track_cte",
                f"{{off_track_cte}} must be a positive number of metres, got {self.off_track_cte}",
            )


@dataclass(frozen=True)
class SourceIngestResult:
    """What one written log holds (``failures`` None without an off-track channel)."""

    out: Path
    frames: int
    origin: str
    failures: int | None
    seconds: float
    replaced: bool = False
    first: str = ""  # where the log's first frame is in the source


@dataclass(frozen=True)
class _Plan:
    frames: list[RecordedFrame]
    info: SimulationInfo
    out: Path
    replaced: bool = False


def _off_track(frame: RecordedFrame, config: SourceIngestConfig) -> bool | None:
    if frame.off_track is not None:
        return frame.off_track
    if config.off_track_cte is not None and "cte" in frame.values:
        return abs(frame.values["cte"]) > config.off_track_cte
    return None


def _info(
    recording: Recording, frames: list[RecordedFrame], name: str, config: SourceIngestConfig
) -> SimulationInfo:
    t_ns = [f.t_ns - frames[0].t_ns for f in frames]
    fps = round((len(t_ns) - 1) / (t_ns[-1] / 1e9), 3) if len(t_ns) > 1 and t_ns[-1] else None
    extra = {
        **recording.extra,
        "source": recording.source.name,
        "first_frame": frames[0].where,
        "timestamp_source": recording.timestamp_source,
    }
    if frames[0].session is not None:
        extra["session_id"] = frames[0].session
    if config.off_track_cte is not None and not any(f.off_track is not None for f in frames):
        extra["off_track_rule"] = f"|cte| > {config.off_track_cte:g} m"
    return SimulationInfo(
        name=name,
        benchmark=config.benchmark,
        role=config.role or default_role(name=name),
        origin=recording.origin,
        simulator=recording.simulator,
        track=recording.track,
        fps=fps,
        extra=extra,
    )


def _why(last: RecordedFrame, first: RecordedFrame, config: SourceIngestConfig) -> str:
    """How a session boundary was found, in words."""
    if first.session != last.session:
        return f"the session id changes from {last.session} to {first.session}"
    step = (first.t_ns - last.t_ns) / 1e9
    if step < 0:
        return f"the time steps back by {-step:.3f} s"
    gap = config.session_gap_s
    return f"the time jumps forward by {step:.1f} s, more than --session-gap {gap:g} s"


def _plans(
    recording: Recording, sessions: Sessions | None, config: SourceIngestConfig, out: Path
) -> list[_Plan]:
    name = config.name or recording.name
    frames = recording.frames
    starts = sessions(recording) if sessions is not None else [0]
    parts = [frames[a:b] for a, b in zip(starts, [*starts[1:], len(frames)], strict=True)]
    for part in parts:
        check_increasing(part, recording.timestamp_source)
    if not config.split_sessions:
        if len(parts) > 1:
            raise LogFormatError(
                f"{parts[1][0].where}: a second recording session starts here "
                f"({_why(parts[0][-1], parts[1][0], config)}; {len(parts)} sessions in "
                f"{recording.source}); pass --split-sessions to write one log per session"
            )
        return [_Plan(frames, _info(recording, frames, name, config), out)]
    return [
        _Plan(part, _info(recording, part, f"{name}-{k}", config), out / f"{name}-{k}.mcap")
        for k, part in enumerate(parts, 1)
    ]


def _write(plan: _Plan, config: SourceIngestConfig, quiet: bool) -> SourceIngestResult:
    started = time.perf_counter()
    origin = plan.frames[0].t_ns
    flags: list[bool | None] = []
    bar = progress_bar(len(plan.frames), f"ingest {plan.info.name}", quiet=quiet)
    with LogWriter(plan.out, plan.info) as writer, bar as advance:
        for frame in plan.frames:
            t = frame.t_ns - origin
            image = frame.image_bytes()
            writer.image(channels.CAMERA, t, image, fmt=image_format(image))
            values = frame.values
            writer.scalars(
                t, {topic: values[k] for k, topic in SCALAR_TOPICS.items() if k in values}
            )
            flag = _off_track(frame, config)
            flags.append(flag)
            if flag is not None:
                writer.flag(channels.OFF_TRACK, t, flag)
            advance(1)
    failures = None if None in flags else len(onset_frames(np.array(flags, dtype=bool)))
    return SourceIngestResult(
        out=plan.out,
        frames=len(plan.frames),
        origin=plan.info.origin,
        failures=failures,
        seconds=time.perf_counter() - started,
        replaced=plan.replaced,
        first=plan.frames[0].where,
    )


def ingest_recording(
    recording: Recording,
    out: str | Path,
    config: SourceIngestConfig | None = None,
    *,
    sessions: Sessions | None = None,
    quiet: bool = False,
) -> list[SourceIngestResult]:
    """Write ``recording`` to ``out`` (an ``.mcap``; a folder with ``config.split_sessions``).

    Every image of every session is checked (JPEG/PNG, one size per log) before the first log
    is written; a log is renamed into place only when complete.

    Raises:
        SettingError: an output that is an input, or exists without ``config.force``.
        LogFormatError: a second session without ``split_sessions``, timestamps that do not
            increase, a bad image (each naming where in the source).
    """
    config = config or SourceIngestConfig()
    target = Path(out)
    if config.split_sessions:
        prepare_target(target, folder=True)
    elif target.is_dir():
        raise SettingError("out", f"{{out}} {target} is a folder; give the .mcap file to write")
    plans = _plans(recording, sessions, config, target)
    inputs = recording.inputs
    plans = [
        _Plan(
            p.frames,
            p.info,
            p.out,
            guard_overwrite(p.out, inputs, force=config.force, describe=describe_log),
        )
        for p in plans
    ]
    for plan in plans:  # every image checked before the first log is written
        check_size = FrameSizes()
        for frame in plan.frames:
            check_size(frame, frame.image_bytes())
    return [_write(plan, config, quiet) for plan in plans]


def ingest_udacity_gym(
    source: str | Path, out: str | Path, config: SourceIngestConfig, *, quiet: bool = False
) -> list[SourceIngestResult]:
    """``ingest udacity-gym``: :func:`workbench.io.udacity_gym.read_udacity_gym`, sessions by
    the Udacity reader's rule (``config.session_gap_s``)."""
    from workbench.io.udacity_gym import gym_sessions, read_udacity_gym

    def sessions(recording: Recording) -> list[int]:
        return gym_sessions(recording, config.session_gap_s)

    return ingest_recording(read_udacity_gym(source), out, config, sessions=sessions, quiet=quiet)


def ingest_donkey(
    tub: str | Path, out: str | Path, config: SourceIngestConfig, *, quiet: bool = False
) -> list[SourceIngestResult]:
    """``ingest donkey``: :func:`workbench.io.donkey.read_tub`, one session per ``_session_id``."""
    from workbench.io.donkey import read_tub, tub_sessions

    return ingest_recording(read_tub(tub), out, config, sessions=tub_sessions, quiet=quiet)


def ingest_ros2(
    bag: str | Path,
    topics: TopicMap,
    out: str | Path,
    config: SourceIngestConfig,
    *,
    quiet: bool = False,
) -> list[SourceIngestResult]:
    """``ingest ros2``: :func:`workbench.io.ros2.read_bag` through ``topics`` (one session)."""
    from workbench.io.ros2 import read_bag

    return ingest_recording(read_bag(bag, topics), out, config, quiet=quiet)
