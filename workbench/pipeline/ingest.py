"""``ingest``: turn logs recorded elsewhere into simulation logs of the workbench contract."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.errors import ConfigError
from workbench.evaluation.events import onset_frames
from workbench.io import channels, udacity
from workbench.io.mcap_log import LogWriter
from workbench.io.metadata import ROLES, SimulationInfo, default_role
from workbench.io.udacity import UdacityLog, frame_timestamps, read_udacity_log
from workbench.progress import progress_bar


@dataclass(frozen=True)
class UdacityIngestConfig:
    """Options of ``workbench ingest udacity``; None means "derive from the log"."""

    name: str | None = None
    benchmark: str = "udacity"
    role: str | None = None
    fps: float | None = None
    skip_missing_images: bool = False

    def __post_init__(self) -> None:
        if self.role is not None and self.role not in ROLES:
            raise ConfigError(f"--role must be one of {', '.join(ROLES)}, got '{self.role}'")
        if self.fps is not None and self.fps <= 0:
            raise ConfigError(f"--fps must be positive, got {self.fps}")


@dataclass(frozen=True)
class IngestResult:
    """What an ingest wrote."""

    out: Path
    frames: int
    skipped_images: int
    variant: str
    timestamp_source: str
    failures: int
    seconds: float


def _simulation_info(
    log: UdacityLog, config: UdacityIngestConfig, timestamp_source: str, fps: float | None
) -> SimulationInfo:
    name = config.name or log.folder.resolve().name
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
        fps=fps,
        extra={
            "csv_variant": log.variant,
            "csv_header": log.header,
            "csv_file": log.csv_path.name,
            "timestamp_source": timestamp_source,
            "skipped_images": len(log.skipped_images),
            "speed_unit": "mph (as the Udacity simulator logs it)",
        },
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
    """
    config = config or UdacityIngestConfig()
    started = time.perf_counter()
    log = read_udacity_log(source, skip_missing_images=config.skip_missing_images)
    t_ns, timestamp_source = frame_timestamps(log, config.fps)
    fps = config.fps
    if fps is None and len(t_ns) > 1 and t_ns[-1] > 0:
        fps = round((len(t_ns) - 1) / (t_ns[-1] / 1e9), 3)
    info = _simulation_info(log, config, timestamp_source, fps)
    out = Path(out)
    bar = progress_bar(len(log.rows), f"ingest {info.name}", quiet=quiet)
    scalar_topics = udacity.SCALAR_TOPICS.items()
    with LogWriter(out, info) as writer, bar as advance:
        for row, t in zip(log.rows, t_ns, strict=True):
            image = udacity.read_image(log, row)
            writer.image(channels.CAMERA, t, image, fmt=udacity.image_format(image))
            values = row.values
            writer.scalars(t, {topic: values[key] for key, topic in scalar_topics if key in values})
            if row.crashed is not None:
                writer.flag(channels.OFF_TRACK, t, row.crashed)
            advance(1)
    return IngestResult(
        out=out,
        frames=len(log.rows),
        skipped_images=len(log.skipped_images),
        variant=log.variant,
        timestamp_source=timestamp_source,
        failures=len(onset_frames(np.array([row.crashed for row in log.rows]))),
        seconds=time.perf_counter() - started,
    )
