"""`workbench export onnx MODEL --out DIR`."""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import QUIET_OPTION, console, guarded

export_app = typer.Typer(
    help="Write the workbench's models in other formats.", no_args_is_help=True
)


@export_app.command("onnx")
@guarded
def onnx(
    model: str = typer.Argument(
        ..., help="A DAVE-2 checkpoint or ensemble folder (sample:dave2-de5, a path)."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for NAME.onnx and NAME.json each."),
    force: bool = typer.Option(False, "--force", help="Replace existing files (never an input)."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Export DAVE-2 networks as ONNX models with sidecars, checked against torch (1e-5)."""
    from workbench.pipeline.export import export_onnx

    for member in export_onnx(model, out, force=force, quiet=quiet):
        console.print(
            f"wrote {member.onnx} and {member.onnx.with_suffix('.json').name} from "
            f"{member.checkpoint.name} (largest |onnx - torch| on the test frames: "
            f"{member.difference:.1e})"
        )


def register(app: typer.Typer) -> None:
    """Add the `export` group to the app."""
    app.add_typer(export_app, name="export")
