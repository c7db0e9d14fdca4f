"""Mahalanobis distance to the nominal frames in the driving network's feature space.

Score of a frame: ``sqrt((phi - mu)^T S^-1 (phi - mu))`` with ``mu`` and ``S`` the mean and
covariance of the nominal reference features (Lee et al., NeurIPS 2018, with one Gaussian: a
regressor has no classes). It reads the file of ``workbench train feature-knn`` (the reference
features of one layer) and fits the Gaussian when it loads. ``S`` is the Ledoit-Wolf shrunk
covariance (Ledoit and Wolf 2004): the nominal covariance of ReLU features is often singular
(units that never fire), and shrinking towards a scaled identity by the amount the data
supports makes it invertible without a tuned constant.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from workbench.errors import ConfigError
from workbench.scoring.base import MAIN_OUTPUT, BenchCase, FrameScores
from workbench.scoring.feature_knn import DEFAULT_MODEL, FEATURES, ReferenceFeatureScorer


@dataclass(frozen=True)
class FeatureMahalanobisConfig:
    """Configuration of the ``feature_mahalanobis`` scorer.

    Attributes:
        model: the file ``workbench train feature-knn`` wrote.
        max_rows: frames computed at once (bounds memory; does not change results).
    """

    model: str = DEFAULT_MODEL
    max_rows: int = 64

    def __post_init__(self) -> None:
        if self.max_rows < 1:
            raise ConfigError(f"feature_mahalanobis: max_rows must be >= 1, got {self.max_rows}")

    def default_label(self) -> str:
        return "mahalanobis"


def ledoit_wolf(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, shrunk covariance)`` of ``(N, D)`` samples (Ledoit and Wolf 2004, eq. 14)."""
    x = np.asarray(features, dtype=np.float64)
    n, d = x.shape
    mean = x.mean(axis=0)
    centred = x - mean
    sample = centred.T @ centred / n
    scale = np.trace(sample) / d
    target_gap = np.sum((sample - scale * np.eye(d)) ** 2)
    # mean over samples of |x x^T - S|_F^2, without forming the N outer products
    norms = np.sum(centred**2, axis=1)
    spread = np.sum(norms**2) - 2 * np.sum((centred @ sample) * centred) + n * np.sum(sample**2)
    beta = min(spread / n**2, target_gap)
    shrinkage = beta / target_gap if target_gap > 0 else 1.0
    covariance = shrinkage * scale * np.eye(d) + (1 - shrinkage) * sample
    if scale <= 0:  # every reference frame has the same features
        covariance = np.eye(d)
    return mean, covariance


class FeatureMahalanobisScorer(ReferenceFeatureScorer):
    """Mahalanobis distance to the nominal feature Gaussian."""

    name = "feature_mahalanobis"
    outputs = (MAIN_OUTPUT,)

    def use_reference(self, reference: torch.Tensor) -> None:
        mean, covariance = ledoit_wolf(reference.double().numpy())
        self.mean = mean
        self.precision = np.linalg.inv(covariance)

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: the Mahalanobis distance; mean = steering."""
        steering, features = self.steering_and_features(frames)
        centred = features.double().numpy() - self.mean
        squared = np.einsum("bi,ij,bj->b", centred, self.precision, centred)
        return {MAIN_OUTPUT: FrameScores(score=np.sqrt(np.maximum(squared, 0.0)), mean=steering)}

    @classmethod
    def head_flops_of(cls, shapes: Mapping[str, Sequence[int]]) -> int:
        size = shapes[FEATURES][1]  # the features' dimension
        return 2 * size * size + 3 * size


BENCH_CASES = (BenchCase("feature_mahalanobis", FeatureMahalanobisConfig(), quick=True),)
CONFIG = FeatureMahalanobisConfig
SCORER = FeatureMahalanobisScorer
