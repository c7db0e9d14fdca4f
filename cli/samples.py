"""`workbench samples --out DIR`: copy the shipped sample logs and models into DIR."""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import console, guarded


@guarded
def samples(
    out: Path = typer.Option(
        Path("sample_logs"), "--out", "-o", help="Folder to copy them into (the README's name)."
    ),
) -> None:
    """Copy the sample logs, the Udacity example and the models shipped with the tool."""
    from workbench.pipeline.samples import copy_samples

    result = copy_samples(out)
    size = sum(p.stat().st_size for p in result.copied) / 1e6
    console.print(
        f"{out}: copied {len(result.copied)} files ({size:.1f} MB) from {result.source}, "
        f"{len(result.up_to_date)} already there"
    )


def register(app: typer.Typer) -> None:
    """Add `samples` to the app."""
    app.command("samples")(samples)
