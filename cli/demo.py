"""`workbench demo`: the end-to-end demo on sample_logs/ (the README's main command)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from workbench import defaults

from ._common import QUIET_OPTION, console, guarded


@guarded
def demo(
    out: Path = typer.Option(
        Path("demo_out"),
        "--out",
        "-o",
        help="Folder for models, derived logs, results, report and recording.",
    ),
    logs: list[Path] | None = typer.Argument(
        None, help="Simulation logs (default: sample_logs/*.mcap)."
    ),
    confidence: float = typer.Option(
        defaults.OPERATING_CONFIDENCE,
        "--confidence",
        help="Confidence level of the printed summary.",
    ),
    selforacle_epochs: int = typer.Option(
        defaults.DEMO_SELFORACLE_EPOCHS,
        "--selforacle-epochs",
        help="Training epochs of the SelfOracle VAE.",
    ),
    scorers: list[str] | None = typer.Option(
        None,
        "--scorer",
        help="Scorers to run instead of the demo's four (NAME[:k=v,...]; {selforacle} stands for "
        "the checkpoint the demo trains).",
    ),
    force: bool = typer.Option(False, "--force", help="Recompute every step instead of resuming."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Score the sample logs with DE5, MC-Dropout, SelfOracle and ThirdEye, evaluate, report, record."""  # noqa: E501 - command help; typer keeps line breaks
    from rich.table import Table

    from workbench.pipeline.demo import DemoConfig, run_demo

    config = DemoConfig(
        out_dir=out,
        logs=tuple(logs or ()),
        confidence=confidence,
        selforacle_epochs=selforacle_epochs,
        force=force,
    )
    if scorers:
        config = replace(config, scorers=tuple(scorers))
    result = run_demo(config, quiet=quiet)
    table = Table(
        "scorer",
        "TTF s",
        "failures",
        "TP",
        "FP",
        "precision",
        "recall",
        "F3",
        title=f"corrected protocol, all anomalous sample logs pooled, confidence {confidence}",
    )
    for row in result.summary.iter_rows(named=True):
        ttf = "avg" if row["ttf"] is None else f"{row['ttf']:g}"
        counts = [str(row[k]) if row[k] is not None else "" for k in ("failures", "tp", "fp")]
        table.add_row(
            row["scorer"],
            ttf,
            *counts,
            # an undefined ratio (no alarm: no precision) is null
            *["-" if row[m] is None else f"{row[m]:.2f}" for m in ("precision", "recall", "f3")],
        )
    console.print(table)
    timings = ", ".join(f"{step} {seconds:.0f} s" for step, seconds in result.seconds.items())
    console.print(
        f"derived logs: {out / 'scored'}\n"
        f"results:      {result.results}\n"
        f"report:       {result.report}\n"
        f"recording:    {result.recording}  (open with: rerun {result.recording})\n"
        f"time:         {timings}"
    )


def register(app: typer.Typer) -> None:
    """Add `demo` to the app."""
    app.command("demo")(demo)
