"""``info``: what a log holds (channels, counts, duration, fps, failures, metadata).

Three kinds of log: a simulation log (``simulate``, ``ingest``), a derived log (``score``: the
simulation log plus scorer channels and a ``source`` record) and a scores-only sidecar
(``score --scores-only``: the scorer channels and the ``source`` record, no camera), which is
described from its score channels and points to its source log.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.contract import onset_frames
from workbench.io import channels, sha256_file
from workbench.io.frame_table import measured_fps, read_frame_table
from workbench.io.log_reader import LogReader
from workbench.io.metadata import scorer_records

SIMULATION_LOG = "simulation log"
DERIVED_LOG = "derived log"
SIDECAR = "scores-only sidecar"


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
    kind: str = SIMULATION_LOG  # or DERIVED_LOG, SIDECAR
    source: dict[str, Any] | None = None  # the ``source`` record (path, sha256) of score outputs
    # a sidecar's source as it is now: {"state": "same" | "changed" | "missing", "sha256": ...}
    source_check: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def log_info(path: str | Path) -> LogSummary:
    """Summarise one log; raises :class:`~workbench.errors.LogFormatError` for a bad file."""
    path = Path(path)
    with LogReader(path) as log:
        topics = log.topics()
        metadata = log.metadata()
        if channels.CAMERA not in topics and channels.SOURCE_METADATA in metadata:
            return _sidecar_info(path, log)
    table = read_frame_table(path)
    onsets = onset_frames(table.df[channels.OFF_TRACK_COLUMN].to_numpy())
    t = table.df[channels.T_NS].to_numpy()
    return LogSummary(
        path=str(path),
        size_bytes=path.stat().st_size,
        channels=_channels(topics),
        frames=table.n_frames,
        duration_s=float((t[-1] - t[0]) / 1e9) if len(t) > 1 else 0.0,
        measured_fps=round(table.measured_fps(), 3),
        failures=len(onsets) if table.has_off_track else None,
        failure_onset_frames=[int(f) for f in onsets],
        simulation=asdict(table.simulation),
        scorers=table.scorers,
        other_metadata=_other_metadata(metadata),
        kind=DERIVED_LOG if channels.SOURCE_METADATA in metadata else SIMULATION_LOG,
        source=metadata.get(channels.SOURCE_METADATA),
    )


def _channels(topics: dict[str, Any]) -> list[ChannelSummary]:
    return [
        ChannelSummary(i.topic, i.schema_name, i.message_count)
        for i in sorted(topics.values(), key=lambda i: i.topic)
    ]


def _other_metadata(metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    own = (channels.SIMULATION_METADATA, channels.SOURCE_METADATA)
    return {
        k: v
        for k, v in metadata.items()
        if k not in own and not k.startswith(channels.SCORER_METADATA_PREFIX)
    }


def _sidecar_info(path: Path, log: LogReader) -> LogSummary:
    """A scores-only sidecar: frames, duration and fps of its scored frames (the timestamps of
    its first score channel); failures are the source log's business (None here)."""
    topics = log.topics()
    metadata = log.metadata()
    scores = sorted(t for t in topics if t.startswith(channels.UNCERTAINTY_PREFIX))
    t = np.array(
        [int(m.log_time) for _, _, m in log.iter_raw(topics=scores[:1])] if scores else [],
        dtype=np.int64,
    )
    return LogSummary(
        path=str(path),
        size_bytes=path.stat().st_size,
        channels=_channels(topics),
        frames=len(t),
        duration_s=float((t[-1] - t[0]) / 1e9) if len(t) > 1 else 0.0,
        measured_fps=round(measured_fps(t), 3),
        failures=None,
        failure_onset_frames=[],
        simulation=asdict(log.simulation()),
        scorers=scorer_records(metadata, str(path)),
        other_metadata=_other_metadata(metadata),
        kind=SIDECAR,
        source=metadata[channels.SOURCE_METADATA],
        source_check=check_source(metadata[channels.SOURCE_METADATA]),
    )


def check_source(record: dict[str, Any]) -> dict[str, Any]:
    """Whether the log a sidecar scores is still the file it was scored from: a sidecar holds
    only scores, by frame, so once its source changes (re-recorded, re-ingested, replaced) they
    describe other frames; a derived log is not checked, it carries its source's frames."""
    path = Path(str(record.get("path", "")))
    try:
        now = sha256_file(path)
    except OSError:
        return {"state": "missing", "sha256": None}
    return {"state": "same" if now == record.get("sha256") else "changed", "sha256": now}
