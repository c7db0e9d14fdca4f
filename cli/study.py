"""`workbench study failsafe`: a campaign with and without the online monitor's fail-safe."""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import ONLINE_THREADS_OPTION, QUIET_OPTION, console, guarded
from ._monitor import (
    CALIBRATION_BENCHMARK_OPTION,
    CONFIDENCE_OPTION,
    QUIET_PERIOD_OPTION,
    SAFE_SPEED_OPTION,
)

study_app = typer.Typer(
    help="Studies over campaigns (the fail-safe in the loop).", no_args_is_help=True
)


@study_app.command("failsafe")
@guarded
def failsafe(
    campaign: Path = typer.Option(..., "--campaign", help="Campaign TOML (campaigns/README.md)."),
    monitor: str = typer.Option(
        ..., "--monitor", help="Scorer of the online monitor (NAME[:k=v,...])."
    ),
    calibration: Path = typer.Option(
        ...,
        "--calibration",
        help="`workbench evaluate` results folder with the scorer's thresholds.",
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Folder for baseline/ and failsafe/ logs and failsafe.parquet."
    ),
    confidence: float = CONFIDENCE_OPTION,
    calibration_benchmark: str | None = CALIBRATION_BENCHMARK_OPTION,
    mode: str = typer.Option("slow", "--failsafe", help="slow or stop."),
    safe_speed: float = SAFE_SPEED_OPTION,
    quiet_period: float = QUIET_PERIOD_OPTION,
    only: list[str] | None = typer.Option(
        None, "--only", help="Only runs whose name contains this text (repeatable: any of them)."
    ),
    threads: int = ONLINE_THREADS_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Record every run of a campaign without and with the fail-safe and tabulate what changed."""
    from rich.table import Table

    from workbench.threads import set_torch_threads

    set_torch_threads(threads)

    from workbench.errors import UsageError
    from workbench.pipeline.campaign import load_campaign
    from workbench.pipeline.failsafe_study import failsafe_study
    from workbench.pipeline.monitor import MonitorOptions

    options = MonitorOptions(
        monitor, calibration, confidence, calibration_benchmark, mode, safe_speed, quiet_period
    )
    runs = [r for r in load_campaign(campaign) if not only or any(text in r.name for text in only)]
    if not runs:
        raise UsageError(f"{campaign}: no run matches --only {' '.join(only or [])}")
    study = failsafe_study(runs, options.build, out, quiet=quiet)  # a fresh monitor per run
    table = Table(
        "role",
        "runs",
        "failures without",
        "failures with",
        "prevented",
        "new",
        "interventions",
        "engaged s",
        "latency p50 ms",
        "p99 ms",
        "frame ms",
    )
    for row in study.totals().iter_rows(named=True):
        table.add_row(
            row["role"], str(row["runs"]), str(row["failures_without"]),
            str(row["failures_with"]), str(row["prevented"]), str(row["new_failures"]),
            str(row["interventions"]), f"{row['intervention_s']:.1f}",
            f"{row['latency_ms_p50']:.1f}", f"{row['latency_ms_p99']:.1f}",
            f"{row['frame_period_ms']:.0f}",
        )  # fmt: skip
    console.print(table)
    label, threshold = study.table["monitor"][0], study.table["threshold"][0]
    console.print(
        f"threshold {threshold:.4g} ({label} at {confidence}); table {study.table_path}; "
        f"{study.seconds:.0f} s"
    )


def register(app: typer.Typer) -> None:
    """Add the `study` group to the app."""
    app.add_typer(study_app, name="study")
