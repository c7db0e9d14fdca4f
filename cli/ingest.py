"""`workbench ingest udacity DIR_OR_CSV --out LOG.mcap`."""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import QUIET_OPTION, console, guarded

ingest_app = typer.Typer(
    help="Turn logs recorded elsewhere into workbench simulation logs (MCAP).", no_args_is_help=True
)


@ingest_app.command("udacity")
@guarded
def udacity(
    source: Path = typer.Argument(
        ..., help="A Udacity log folder (with driving_log.csv and IMG/) or the CSV itself."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="The .mcap log to write."),
    name: str | None = typer.Option(None, help="Simulation name (default: the folder name)."),
    benchmark: str = typer.Option("udacity", help="Benchmark the simulation belongs to."),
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
    quiet: bool = QUIET_OPTION,
) -> None:
    """Ingest a driving_log.csv of the Udacity simulator or one of its research forks."""
    from workbench.pipeline.ingest import UdacityIngestConfig, ingest_udacity

    config = UdacityIngestConfig(
        name=name, benchmark=benchmark, role=role, fps=fps, skip_missing_images=skip_missing_images
    )
    result = ingest_udacity(source, out, config, quiet=quiet)
    skipped = (
        f", skipped {result.skipped_images} frames with missing images"
        if result.skipped_images
        else ""
    )
    console.print(
        f"wrote {result.out}: {result.frames} frames ({result.variant} CSV, timestamps from the "
        f"{result.timestamp_source}), {result.failures} failures{skipped}, "
        f"in {result.seconds:.2f} s"
    )


def register(app: typer.Typer) -> None:
    """Add the `ingest` group to the app."""
    app.add_typer(ingest_app, name="ingest")
