"""`workbench train selforacle LOG.mcap... [--out PATH]`: the SelfOracle VAE baseline."""

from __future__ import annotations

from pathlib import Path

import typer

from workbench import defaults
from workbench.resources import SELFORACLE_MODEL

from ._common import QUIET_OPTION, console, guarded
from .train import train_app


@guarded
def selforacle(
    logs: list[Path] = typer.Argument(
        ..., help="Nominal simulation logs (.mcap); every camera frame is a training sample."
    ),
    out: Path = typer.Option(
        Path(SELFORACLE_MODEL),
        "--out",
        "-o",
        help="Checkpoint to write (.safetensors + .json card; 157 MB); by default where the "
        "`selforacle` scorer looks.",
    ),
    epochs: int = typer.Option(defaults.SELFORACLE_EPOCHS, "--epochs", help="Training epochs."),
    seed: int = typer.Option(
        0, "--seed", help="Seed of the initial weights, the shuffling and the latent noise."
    ),
    batch_size: int = typer.Option(defaults.SELFORACLE_BATCH_SIZE, "--batch-size"),
    learning_rate: float = typer.Option(
        defaults.SELFORACLE_LEARNING_RATE, "--lr", help="Adam learning rate."
    ),
    kl_weight: float = typer.Option(
        defaults.SELFORACLE_KL_WEIGHT,
        "--kl-weight",
        help="Weight of the KL term of the loss (0 = upstream's track1-MSE-latent2; 1 = its VAE).",
    ),
    every: int = typer.Option(1, "--every", help="Use every k-th frame of each log."),
    threads: int = typer.Option(1, "--threads", help="torch CPU threads."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Train the SelfOracle VAE (dense 512, latent 2) on nominal frames; the score is its reconstruction MSE."""  # noqa: E501 - command help; typer keeps line breaks
    from workbench.pipeline.train_selforacle import train_selforacle_from_logs

    result = train_selforacle_from_logs(
        logs,
        out,
        epochs=epochs,
        seed=seed,
        batch_size=batch_size,
        learning_rate=learning_rate,
        kl_weight=kl_weight,
        every=every,
        threads=threads,
        quiet=quiet,
    )
    console.print(
        f"wrote {result.out}: SelfOracle VAE on {result.n_frames} frames, "
        f"loss {result.losses[0]:.1f} -> {result.losses[-1]:.1f} in {result.seconds:.1f} s"
    )


def register(app: typer.Typer) -> None:
    """Add `selforacle` to the `train` group (see cli/train.py)."""
    train_app.command("selforacle")(selforacle)
