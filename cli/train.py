"""`workbench train ...`: a command group, one subcommand per model family."""

from __future__ import annotations

import typer

train_app = typer.Typer(help="Train driving models (dave2) and baseline models (selforacle).", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    """Add the `train` group to the app."""
    app.add_typer(train_app, name="train")
