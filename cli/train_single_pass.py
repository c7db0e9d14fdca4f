"""`workbench train laplace|feature-knn LOG.mcap... [--out PATH]`: the single-pass predictors."""

from __future__ import annotations

from pathlib import Path

import typer

from workbench.resources import FEATURE_KNN_MODEL, LAPLACE_MODEL, SINGLE_PASS_DRIVER

from ._common import QUIET_OPTION, console, guarded
from .train import train_app

LOGS_ARGUMENT = typer.Argument(
    ..., help="Nominal simulation logs (.mcap); every on-track camera frame is a sample."
)
DRIVER_OPTION = typer.Option(
    SINGLE_PASS_DRIVER,
    "--model",
    "-m",
    help="The DAVE-2 checkpoint it approximates (default: DE5 member 0).",
)
EVERY_OPTION = typer.Option(1, "--every", help="Use every k-th frame of each log.")


@guarded
def laplace(
    logs: list[Path] = LOGS_ARGUMENT,
    out: Path = typer.Option(
        Path(LAPLACE_MODEL),
        "--out",
        "-o",
        help="File to write (.safetensors + .json card); by default where `laplace` looks.",
    ),
    model: str = DRIVER_OPTION,
    every: int = EVERY_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Fit a last-layer Laplace approximation (GGN of fc4; prior precision and noise by marginal likelihood) on the recorded steering."""  # noqa: E501 - command help; typer keeps line breaks
    from workbench.pipeline.train_laplace import fit_laplace_from_logs

    result = fit_laplace_from_logs(logs, out, driver=model, every=every, quiet=quiet)
    fit = result.details
    console.print(
        f"wrote {result.out}: last-layer Laplace on {result.n_frames} frames, prior precision "
        f"{fit['prior_precision']:.4g}, noise variance {fit['noise_variance']:.4g}, "
        f"log evidence {fit['log_marginal_likelihood']:.1f}, in {result.seconds:.1f} s"
    )


@guarded
def feature_knn(
    logs: list[Path] = LOGS_ARGUMENT,
    out: Path = typer.Option(
        Path(FEATURE_KNN_MODEL),
        "--out",
        "-o",
        help="File to write (.safetensors + .json card); by default where `feature_knn` and "
        "`feature_mahalanobis` look.",
    ),
    model: str = DRIVER_OPTION,
    layer: str = typer.Option(
        "fc3", "--layer", help="Dense layer whose activations are the features: fc1, fc2, fc3."
    ),
    every: int = EVERY_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Store the driving model's features of nominal frames: the reference of feature_knn and feature_mahalanobis."""  # noqa: E501 - command help; typer keeps line breaks
    from workbench.pipeline.train_feature_knn import fit_feature_knn_from_logs

    result = fit_feature_knn_from_logs(
        logs, out, driver=model, layer=layer, every=every, quiet=quiet
    )
    ref = result.details
    console.print(
        f"wrote {result.out}: {result.n_frames} reference frames of {ref['dimensions']} {layer} "
        f"features ({ref['bytes_per_frame']} B each), in {result.seconds:.1f} s"
    )


def register(app: typer.Typer) -> None:
    """Add `laplace` and `feature-knn` to the `train` group (see cli/train.py)."""
    train_app.command("laplace")(laplace)
    train_app.command("feature-knn")(feature_knn)
