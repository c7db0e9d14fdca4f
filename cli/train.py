"""`workbench train ...`: a command group, one subcommand per model family.

`workbench train dave2 LOG.mcap... --out PATH [--members N] [--mutant OP:PARAM] [--dropout RATE]`
"""

from __future__ import annotations

from pathlib import Path

import typer

from workbench import defaults

from ._common import QUIET_OPTION, console, guarded

train_app = typer.Typer(
    help="Train driving models (dave2) and baseline models (selforacle).", no_args_is_help=True
)


@train_app.command("dave2")
@guarded
def dave2(
    logs: list[Path] = typer.Argument(
        ..., help="Nominal simulation logs (.mcap) with camera and expert steering."
    ),
    out: Path = typer.Option(
        ...,
        "--out",
        "-o",
        help="Checkpoint (.safetensors) to write, or the ensemble folder with --members > 1.",
    ),
    members: int = typer.Option(
        1, "--members", "-n", help="Train an ensemble of N models differing only in seed."
    ),
    mutant: str | None = typer.Option(
        None,
        "--mutant",
        help="Inject a fault, OP:PARAM (e.g. change_activation:elu, change_loss:mae).",
    ),
    dropout: float = typer.Option(
        0.0,
        "--dropout",
        help="Dropout rate after every hidden layer (> 0: the MC-Dropout variant).",
    ),
    epochs: int = typer.Option(
        defaults.DAVE2_EPOCHS,
        "--epochs",
        help="Maximum epochs (early stopping usually ends sooner).",
    ),
    patience: int = typer.Option(
        defaults.DAVE2_PATIENCE,
        "--patience",
        help="Epochs without validation improvement before stopping.",
    ),
    min_delta: float = typer.Option(
        defaults.DAVE2_MIN_DELTA,
        "--min-delta",
        help="Smallest validation-loss decrease that counts as improvement.",
    ),
    batch_size: int = typer.Option(defaults.DAVE2_BATCH_SIZE, "--batch-size"),
    learning_rate: float = typer.Option(
        defaults.DAVE2_LEARNING_RATE, "--lr", help="Adam learning rate."
    ),
    augment: float = typer.Option(
        defaults.AUGMENT_PROBABILITY,
        "--augment",
        help="Fraction of training samples augmented (0 = none).",
    ),
    every: int = typer.Option(1, "--every", help="Use every k-th frame of each log."),
    seed: int = typer.Option(
        0, "--seed", help="Seed of the first member (member i uses seed + i)."
    ),
    threads: int = typer.Option(1, "--threads", help="torch CPU threads."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Train DAVE-2 (the paper's recipe: Adam 1e-4, MSE, batch 128, early stopping, 80/20 split)."""
    from workbench.models.augmentation import AugmentConfig
    from workbench.models.training import TrainConfig
    from workbench.pipeline.train import Dave2TrainOptions, train_dave2_models

    options = Dave2TrainOptions(
        members=members, seed=seed, dropout=dropout, mutant=mutant, every=every, threads=threads
    )
    config = TrainConfig(
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        patience=patience,
        min_delta=min_delta,
        seed=seed,
        augment=AugmentConfig(probability=augment),
    )
    result = train_dave2_models(logs, out, options, config, quiet=quiet)
    losses = ", ".join(f"{v:.4f}" for v in result.val_losses)
    what = f"{members} members" if members > 1 else "1 model"
    console.print(
        f"wrote {result.out}: {what} on {result.n_samples} frames, validation loss {losses}, "
        f"epochs {result.epochs}, in {result.seconds:.1f} s"
    )


def register(app: typer.Typer) -> None:
    """Add the `train` group to the app."""
    app.add_typer(train_app, name="train")
