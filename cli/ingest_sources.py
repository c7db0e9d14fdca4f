"""`workbench ingest udacity-gym DIR`, `ingest donkey TUB`, `ingest ros2 BAG --camera ...`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from workbench import defaults

from ._common import QUIET_OPTION, console, failure_count, guarded
from .ingest import ingest_app

if TYPE_CHECKING:
    from workbench.pipeline.ingest.sources import SourceIngestConfig, SourceIngestResult

OUT = typer.Option(
    ...,
    "--out",
    "-o",
    help="The .mcap log to write; with --split-sessions a folder (NAME-1.mcap, NAME-2.mcap, ...).",
)
NAME = typer.Option(None, help="Simulation name (default: the recording's folder name).")
BENCHMARK = typer.Option(defaults.INGESTED_BENCHMARK, help="Benchmark the simulation belongs to.")
ROLE = typer.Option(
    None, help="nominal or anomalous (default: nominal when the name says nominal/normal)."
)
SPLIT = typer.Option(
    False, "--split-sessions", help="One log per recording session, in the --out folder."
)
OFF_TRACK_CTE = typer.Option(
    None,
    "--off-track-cte",
    help="Metres: without an off-track flag in the source, off track while |cte| exceeds this.",
)
FORCE = typer.Option(False, "--force", help="Replace existing output files (never an input).")


def _config(**options: Any) -> SourceIngestConfig:
    from workbench.pipeline.ingest.sources import SourceIngestConfig

    return SourceIngestConfig(**options)


def _report(results: list[SourceIngestResult], split: bool) -> None:
    for result in results:
        verb = "replaced" if result.replaced else "wrote"
        first = f" from {result.first}" if split else ""
        console.print(
            f"{verb} {result.out}: {result.frames} frames{first} ({result.origin}), "
            f"{failure_count(result.failures)}, in {result.seconds:.2f} s"
        )


@ingest_app.command("udacity-gym")
@guarded
def udacity_gym(
    source: Path = typer.Argument(..., help="A udacity-gym log folder (log.csv and image/)."),
    out: Path = OUT,
    name: str | None = NAME,
    benchmark: str = BENCHMARK,
    role: str | None = ROLE,
    split_sessions: bool = SPLIT,
    session_gap: float = typer.Option(
        10.0, "--session-gap", help="Seconds: a longer forward jump starts a new session."
    ),
    off_track_cte: float | None = OFF_TRACK_CTE,
    force: bool = FORCE,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Ingest the log.csv and frames of udacity-gym's LogObservationCallback."""
    from workbench.pipeline.ingest.sources import ingest_udacity_gym

    config = _config(
        name=name, benchmark=benchmark, role=role, force=force, split_sessions=split_sessions,
        session_gap_s=session_gap, off_track_cte=off_track_cte,
    )  # fmt: skip
    _report(ingest_udacity_gym(source, out, config, quiet=quiet), split_sessions)


@ingest_app.command("donkey")
@guarded
def donkey(
    tub: Path = typer.Argument(..., help="A Donkey Car tub folder (manifest.json, catalogs)."),
    out: Path = OUT,
    name: str | None = NAME,
    benchmark: str = BENCHMARK,
    role: str | None = ROLE,
    split_sessions: bool = SPLIT,
    off_track_cte: float | None = OFF_TRACK_CTE,
    force: bool = FORCE,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Ingest a Donkey Car tub (v2); deleted records are skipped, each _session_id is a session."""
    from workbench.pipeline.ingest.sources import ingest_donkey

    config = _config(
        name=name, benchmark=benchmark, role=role, force=force, split_sessions=split_sessions,
        off_track_cte=off_track_cte,
    )  # fmt: skip
    _report(ingest_donkey(tub, out, config, quiet=quiet), split_sessions)


@ingest_app.command("ros2")
@guarded
def ros2(
    bag: Path = typer.Argument(..., help="A ROS 2 bag folder (metadata.yaml and .mcap)."),
    out: Path = OUT,
    camera: str | None = typer.Option(None, help="sensor_msgs/msg/CompressedImage topic."),
    steering: str | None = typer.Option(
        None, help="Steering topic: TOPIC (its data field) or TOPIC:FIELD.PATH."
    ),
    speed: str | None = typer.Option(None, help="Speed topic (m/s), as --steering."),
    cte: str | None = typer.Option(None, help="Lateral offset topic (m, + = left), as --steering."),
    off_track: str | None = typer.Option(None, "--off-track", help="Boolean off-track topic."),
    topic_map: Path | None = typer.Option(
        None, "--map", help="TOML file with the topic map (the options above override it)."
    ),
    steering_unit: str | None = typer.Option(
        None, help="rad (REP 103 wheel angle, default) or normalised ([-1, 1], + = left)."
    ),
    max_steering_angle: float | None = typer.Option(
        None, "--max-steering-angle", help="Degrees of wheel angle at full lock (default 25)."
    ),
    max_hold: float | None = typer.Option(
        None, "--max-hold", help="Seconds a topic's latest value may be old at a frame (default 1)."
    ),
    name: str | None = NAME,
    benchmark: str = BENCHMARK,
    role: str | None = ROLE,
    off_track_cte: float | None = OFF_TRACK_CTE,
    force: bool = FORCE,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Ingest a ROS 2 bag: the camera's frames with the latest value of each other topic."""
    from workbench.io.ros2 import read_topic_map
    from workbench.pipeline.ingest.sources import ingest_ros2

    topics = read_topic_map(
        topic_map, camera=camera, steering=steering, speed=speed, cte=cte, off_track=off_track,
        steering_unit=steering_unit, max_steering_angle_deg=max_steering_angle,
        max_hold_s=max_hold,
    )  # fmt: skip
    config = _config(
        name=name, benchmark=benchmark, role=role, force=force, off_track_cte=off_track_cte
    )
    _report(ingest_ros2(bag, topics, out, config, quiet=quiet), False)
