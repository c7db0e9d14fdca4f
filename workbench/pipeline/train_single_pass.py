"""``train laplace`` and ``train feature-knn``: fit the single-pass predictors on nominal logs.

Both read the camera frames (and, for Laplace, the recorded steering) of nominal logs, run the
driving model once over them, and write one file (:mod:`workbench.models.fitted_heads`): the
driving model's weights with the Laplace posterior covariance, or with the reference features.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench import __version__
from workbench.errors import ConfigError, InputError
from workbench.io.log_reader import LogReader


@dataclass
class SinglePassFitResult:
    """What a fit wrote: the file, the frames it saw, the fitted numbers for the message."""

    out: Path
    n_frames: int
    seconds: float
    details: dict[str, Any]


@dataclass(frozen=True)
class _NominalFeatures:
    driver: Any
    driver_card: dict[str, Any]
    steering: np.ndarray  # (N,) recorded steering, the targets
    features: np.ndarray  # (N, D) float32
    sources: list[dict[str, Any]]


def _nominal_features(
    logs: Sequence[str | Path], driver: str, layer: str, every: int, what: str, quiet: bool
) -> _NominalFeatures:
    """The driving model and the ``layer`` features of every ``every``-th on-track frame of the
    nominal ``logs`` (an anomalous log is an :class:`InputError`)."""
    import torch

    from workbench.models.checkpoints import checkpoint_sha256, load_checkpoint
    from workbench.models.features import forward_with_features
    from workbench.models.preprocessing import small_batch_to_tensor
    from workbench.pipeline.train import load_training_data
    from workbench.progress import progress_bar
    from workbench.resources import portable_model_name
    from workbench.scoring.base import model_file

    if every < 1:
        raise ConfigError(f"--every must be >= 1, got {every}")
    for path in map(Path, logs):
        with LogReader(path) as log:
            role = log.simulation().role
        if role != "nominal":
            raise InputError(f"{path}: role '{role}'; {what} fits on nominal logs only")
    weights = model_file(driver, None, "DAVE-2 checkpoint", "workbench train dave2 ...")
    weights = weights.with_suffix(".safetensors")
    model, card = load_checkpoint(weights, expect="dave2")
    data = load_training_data(logs, every=every)
    model.eval()
    batches = range(0, len(data.images), 256)
    parts = []
    with (
        progress_bar(
            len(batches), f"{what} features ({len(data.images)} frames)", quiet=quiet
        ) as advance,
        torch.inference_mode(),
    ):
        for start in batches:
            x = small_batch_to_tensor(data.images[start : start + 256])
            parts.append(forward_with_features(model, x, layer)[1].numpy())
            advance(1)
    driver_card = {
        "model": portable_model_name(weights),
        "sha256": checkpoint_sha256(weights),
        "config": card.get("config", {}),
    }
    return _NominalFeatures(
        model, driver_card, data.steering.astype(np.float64), np.concatenate(parts), data.sources
    )


def _card(architecture: str, found: _NominalFeatures, layer: str, every: int) -> dict[str, Any]:
    from workbench.models.preprocessing import DESCRIPTION

    return {
        "architecture": architecture,
        "driver": found.driver_card,
        "layer": layer,
        "every": every,
        "preprocessing": DESCRIPTION,
        "training_data": found.sources,
        "workbench_version": __version__,
    }


def fit_laplace_from_logs(
    logs: Sequence[str | Path],
    out: str | Path,
    *,
    driver: str,
    every: int = 1,
    quiet: bool = True,
) -> SinglePassFitResult:
    """Fit the last-layer Laplace approximation of ``driver`` on the nominal ``logs``' frames
    (targets: their recorded steering) and write it to ``out``."""
    from workbench.models.features import PENULTIMATE
    from workbench.models.fitted_heads import save_fitted_head
    from workbench.models.laplace import fit_last_layer_laplace
    from workbench.scoring.laplace import COVARIANCE

    started = time.perf_counter()
    found = _nominal_features(logs, driver, PENULTIMATE, every, "laplace", quiet)
    last = found.driver.fc4
    fit = fit_last_layer_laplace(
        found.features,
        found.steering,
        last.weight.detach().double().numpy()[0],
        float(last.bias.detach()[0]),
    )
    details = {
        "prior_precision": fit.prior_precision,
        "noise_variance": fit.noise_variance,
        "log_marginal_likelihood": fit.log_marginal_likelihood,
    }
    card = _card("laplace", found, PENULTIMATE, every) | {"fit": details}
    path = save_fitted_head(out, found.driver, {COVARIANCE: fit.covariance}, card)
    return SinglePassFitResult(path, fit.n_frames, time.perf_counter() - started, details)


def fit_feature_knn_from_logs(
    logs: Sequence[str | Path],
    out: str | Path,
    *,
    driver: str,
    layer: str,
    every: int = 1,
    quiet: bool = True,
) -> SinglePassFitResult:
    """Store ``driver``'s ``layer`` features of the nominal ``logs``' frames in ``out`` (the
    reference of ``feature_knn`` and ``feature_mahalanobis``)."""
    from workbench.models.features import check_layer
    from workbench.models.fitted_heads import save_fitted_head
    from workbench.scoring.feature_knn import FEATURES

    started = time.perf_counter()
    check_layer(layer, "train feature-knn")
    found = _nominal_features(logs, driver, layer, every, "feature-knn", quiet)
    reference = np.ascontiguousarray(found.features, dtype=np.float32)
    details = {"dimensions": reference.shape[1], "bytes_per_frame": reference.shape[1] * 4}
    card = _card("feature_knn", found, layer, every) | {"reference": details}
    path = save_fitted_head(out, found.driver, {FEATURES: reference}, card)
    return SinglePassFitResult(path, len(reference), time.perf_counter() - started, details)
