"""`workbench train selforacle` (being built)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add `selforacle` to the `train` group (see cli/train.py)."""
