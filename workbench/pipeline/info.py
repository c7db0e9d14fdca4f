"""``info``: what a log holds (channels, counts, duration, fps, failures, metadata)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from workbench.evaluation.events import onset_frames
from workbench.io import channels
from workbench.io.frame_table import read_frame_table
from workbench.io.mcap_log import LogReader


@dataclass(frozen=True)
class ChannelSummary:
    topic: str
    schema: str
    messages: int


@dataclass(frozen=True)
class LogSummary:
    """The answer of :func:`log_info` (``asdict`` gives the ``--json`` output)."""

    path: str
    size_bytes: int
    channels: list[ChannelSummary]
    frames: int
    duration_s: float
    measured_fps: float
    failures: int | None  # None: no /track/off_track channel, so failures are unknown
    failure_onset_frames: list[int]
    simulation: dict[str, Any]
    scorers: dict[str, Any] = field(default_factory=dict)
    other_metadata: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def log_info(path: str | Path) -> LogSummary:
    """Summarise one log; raises :class:`~workbench.errors.LogFormatError` for a bad file."""
    path = Path(path)
    table = read_frame_table(path)
    with LogReader(path) as log:
        topics = log.topics()
        metadata = log.metadata()
    onsets = onset_frames(table.df[channels.OFF_TRACK_COLUMN].to_numpy())
    t = table.df[channels.T_NS].to_numpy()
    return LogSummary(
        path=str(path),
        size_bytes=path.stat().st_size,
        channels=[
            ChannelSummary(i.topic, i.schema_name, i.message_count)
            for i in sorted(topics.values(), key=lambda i: i.topic)
        ],
        frames=table.n_frames,
        duration_s=float((t[-1] - t[0]) / 1e9) if len(t) > 1 else 0.0,
        measured_fps=round(table.measured_fps(), 3),
        failures=len(onsets) if table.has_off_track else None,
        failure_onset_frames=[int(f) for f in onsets],
        simulation=asdict(table.simulation),
        scorers=table.scorers,
        other_metadata={
            k: v
            for k, v in metadata.items()
            if k != channels.SIMULATION_METADATA
            and not k.startswith(channels.SCORER_METADATA_PREFIX)
        },
    )
