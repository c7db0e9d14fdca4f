"""`workbench ingest udacity DIR_OR_CSV... --out LOG.mcap|DIR` (the other formats:
:mod:`.ingest_sources`)."""

from __future__ import annotations

from pathlib import Path

import typer

from workbench import defaults

from ._common import QUIET_OPTION, console, failure_count, guarded

ingest_app = typer.Typer(
    help="Turn logs recorded elsewhere into workbench simulation logs (MCAP).", no_args_is_help=True
)


@ingest_app.command("udacity")
@guarded
def udacity(
    sources: list[Path] = typer.Argument(
        ...,
        help="Udacity log folders (with driving_log.csv and IMG/) or the CSVs themselves.",
    ),
    out: Path = typer.Option(
        ...,
        "--out",
        "-o",
        help="The .mcap log to write; a folder (OUT/NAME.mcap each) for several recordings "
        "or --split-sessions.",
    ),
    name: str | None = typer.Option(None, help="Simulation name (default: the folder name)."),
    benchmark: str = typer.Option(
        defaults.UDACITY_BENCHMARK, help="Benchmark the simulation belongs to."
    ),
    role: str | None = typer.Option(
        None, help="nominal or anomalous (default: nominal when the name says nominal/Normal)."
    ),
    fps: float | None = typer.Option(
        None, help="Frame rate, needed when neither image names nor a time column carry timestamps."
    ),
    skip_missing_images: bool = typer.Option(
        False,
        "--skip-missing-images",
        help="Ingest the frames whose images exist; count the others.",
    ),
    split_sessions: bool = typer.Option(
        False,
        "--split-sessions",
        help="One log per recording session (NAME-1.mcap, NAME-2.mcap, ... in the --out folder).",
    ),
    session_gap: float = typer.Option(
        10.0,
        "--session-gap",
        help="Seconds: a forward jump of more than this between frames starts a new session "
        "(so does a step back).",
    ),
    force: bool = typer.Option(
        False, "--force", help="Replace existing output files (never an input)."
    ),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Ingest a driving_log.csv of the Udacity simulator or one of its research forks."""
    from workbench.pipeline.ingest import UdacityIngestConfig, ingest_recordings, ingest_udacity

    config = UdacityIngestConfig(
        name=name,
        benchmark=benchmark,
        role=role,
        fps=fps,
        skip_missing_images=skip_missing_images,
        force=force,
        split_sessions=split_sessions,
        session_gap_s=session_gap,
    )
    if split_sessions or len(sources) > 1:
        results = ingest_recordings(sources, out, config, quiet=quiet)
    else:
        results = [ingest_udacity(sources[0], out, config, quiet=quiet)]
    for result in results:
        for warning in result.warnings:
            console.print(f"warning: {warning}")
        skipped = (
            f", skipped {result.skipped_images} frames with missing images"
            if result.skipped_images
            else ""
        )
        verb = "replaced" if result.replaced else "wrote"
        lines = f" from line {result.first_line}" if split_sessions else ""
        console.print(
            f"{verb} {result.out}: {result.frames} frames{lines} ({result.variant} CSV, "
            f"timestamps from the {result.timestamp_source}), {failure_count(result.failures)}"
            f"{skipped}, in {result.seconds:.2f} s"
        )


def register(app: typer.Typer) -> None:
    """Add the `ingest` group to the app."""
    from . import ingest_sources  # noqa: F401 - adds udacity-gym, donkey and ros2 to the group

    app.add_typer(ingest_app, name="ingest")
