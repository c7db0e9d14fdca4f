"""``train feature-knn``: store a driving model's features of nominal frames, the reference of
``feature_knn`` and ``feature_mahalanobis``, with the model's weights
(:mod:`workbench.models.fitted_heads`)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.pipeline.train import SinglePassFitResult, nominal_features, single_pass_card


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
    found = nominal_features(logs, driver, layer, every, "feature-knn", quiet)
    reference = np.ascontiguousarray(found.features, dtype=np.float32)
    details = {"dimensions": reference.shape[1], "bytes_per_frame": reference.shape[1] * 4}
    card = single_pass_card("feature_knn", found, layer, every) | {"reference": details}
    path = save_fitted_head(out, found.driver, {FEATURES: reference}, card)
    return SinglePassFitResult(path, len(reference), time.perf_counter() - started, details)
