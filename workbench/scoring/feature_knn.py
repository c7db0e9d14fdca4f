"""Distance to the nominal frames in the driving network's own feature space (deep kNN).

Score of a frame: the Euclidean distance from its features to the ``k``-th nearest of the
nominal reference frames' features (Sun et al., ICML 2022, "Out-of-distribution detection with
deep nearest neighbors"; pytorch-ood's ``KNN``). The features are the activations of one hidden
dense layer of the driving model (``fc3``, the penultimate, by default: chosen at
``workbench train feature-knn --layer``), read in the pass that predicts the steering.

Normalisation (``normalisation=``): ``standard`` (default) divides every feature by its nominal
standard deviation after removing the nominal mean, so that no unit dominates by its scale; a
regressor's steering is linear in the size of its features, which Sun et al.'s ``l2``
normalisation (for classifiers, whose feature norm is a confound) would discard; ``none`` uses
the raw activations. A feature constant on the nominal frames (a dead ReLU) keeps its raw unit.

The search is exact: every distance to every reference frame, in chunks of ``max_rows`` frames
(memory ``max_rows x reference frames x 4`` bytes). The file stores the reference features in
fp32: ``4 x D`` bytes per reference frame (40 B at ``fc3``, 200 B at ``fc2``, 400 B at ``fc1``).
``k`` = 20 by default, one second of frames at the simulator's 20 fps: consecutive frames are
near copies, so the distance to the 20th neighbour measures closeness to the nominal frames
rather than to one moment of one run (which matters most when the reference run is scored).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from workbench.errors import ConfigError
from workbench.resources import FEATURE_KNN_MODEL
from workbench.scoring.base import MAIN_OUTPUT, BenchCase, FrameScores
from workbench.scoring.single_pass import FittedHeadScorer

DEFAULT_MODEL = FEATURE_KNN_MODEL
TRAIN_HINT = "workbench train feature-knn NOMINAL.mcap"
FEATURES = "features"
NORMALISATIONS = ("standard", "l2", "none")


@dataclass(frozen=True)
class FeatureKnnConfig:
    """Configuration of the ``feature_knn`` scorer.

    Attributes:
        model: the file ``workbench train feature-knn`` wrote.
        k: which nearest neighbour's distance is the score (1 = the nearest).
        normalisation: ``standard``, ``l2`` or ``none`` (module docstring).
        max_rows: frames searched at once (bounds memory; does not change results).
    """

    model: str = DEFAULT_MODEL
    k: int = 20
    normalisation: str = "standard"
    max_rows: int = 64

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ConfigError(f"feature_knn: k must be >= 1, got {self.k}")
        if self.normalisation not in NORMALISATIONS:
            raise ConfigError(
                f"feature_knn: normalisation '{self.normalisation}' is not one of "
                f"{', '.join(NORMALISATIONS)}"
            )
        if self.max_rows < 1:
            raise ConfigError(f"feature_knn: max_rows must be >= 1, got {self.max_rows}")

    def default_label(self) -> str:
        return f"knn{self.k}"


class FeatureNormaliser:
    """The normalisation of :class:`FeatureKnnConfig` with the reference's statistics."""

    def __init__(self, reference: torch.Tensor, kind: str) -> None:
        self.kind = kind
        self.mean = reference.mean(dim=0)
        std = reference.std(dim=0, correction=0)
        self.std = torch.where(std > 0, std, torch.ones_like(std))

    def __call__(self, features: torch.Tensor) -> torch.Tensor:
        if self.kind == "standard":
            return (features - self.mean) / self.std
        if self.kind == "l2":
            return features / features.norm(dim=1, keepdim=True).clamp_min(1e-12)
        return features


def kth_neighbour_distance(
    queries: torch.Tensor, reference: torch.Tensor, k: int, max_rows: int
) -> np.ndarray:
    """``(B,)`` Euclidean distance of each query to its ``k``-th nearest reference row (exact)."""
    if k > len(reference):
        raise ConfigError(f"feature_knn: k={k} but the reference holds {len(reference)} frames")
    out = np.empty(len(queries), dtype=np.float64)
    for start in range(0, len(queries), max_rows):
        chunk = queries[start : start + max_rows]
        distances = torch.cdist(
            chunk[None], reference[None], compute_mode="donot_use_mm_for_euclid_dist"
        )[0]
        kth = torch.topk(distances, k, dim=1, largest=False).values[:, -1]
        out[start : start + len(chunk)] = kth.double().numpy()
    return out


def reference_features(head: dict[str, torch.Tensor], where: str) -> torch.Tensor:
    """The stored ``(N, D)`` reference features as fp32, checked."""
    reference = head[FEATURES].float()
    if reference.ndim != 2 or len(reference) == 0:
        raise ConfigError(f"{where}: reference features of shape {tuple(reference.shape)}")
    return reference


class ReferenceFeatureScorer(FittedHeadScorer):
    """What ``feature_knn`` and ``feature_mahalanobis`` share: the file of ``train feature-knn``
    (the driving model and its reference features); subclasses fit what they need of the
    reference in :meth:`use_reference`."""

    architecture = "feature_knn"
    head_tensors = (FEATURES,)
    model_description = "feature-space reference"
    train_hint = TRAIN_HINT

    def __init__(
        self, config: Any, driver: nn.Module, head: dict[str, torch.Tensor], card: dict[str, Any]
    ) -> None:
        from workbench.models.features import PENULTIMATE

        self.config = config
        self.card = card
        self._set_driver(driver, card.get("layer", PENULTIMATE))
        reference = reference_features(head, self.name)  # type: ignore[attr-defined]
        self.head = {FEATURES: reference}
        self.use_reference(reference)

    def use_reference(self, reference: torch.Tensor) -> None:
        raise NotImplementedError

    @classmethod
    def with_random_weights(cls, config: Any) -> Any:
        """A random DAVE-2 with random reference features (benchmarks): ReLU features, >= 0."""
        from workbench.models.dave2 import Dave2

        reference = torch.rand(BENCH_REFERENCE_FRAMES, 10)
        return cls(config, Dave2(), {FEATURES: reference}, {})


class FeatureKnnScorer(ReferenceFeatureScorer):
    """Distance to the ``k``-th nearest nominal frame in the driving network's feature space."""

    name = "feature_knn"
    outputs = (MAIN_OUTPUT,)

    def use_reference(self, reference: torch.Tensor) -> None:
        if self.config.k > len(reference):
            raise ConfigError(
                f"feature_knn: k={self.config.k} but the reference holds {len(reference)} frames"
            )
        self.normalise = FeatureNormaliser(reference, self.config.normalisation)
        self.reference = self.normalise(reference).contiguous()

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: the distance to the ``k``-th nearest reference frame; mean = steering."""
        steering, features = self.steering_and_features(frames)
        distance = kth_neighbour_distance(
            self.normalise(features), self.reference, self.config.k, self.config.max_rows
        )
        return {MAIN_OUTPUT: FrameScores(score=distance, mean=steering)}

    @classmethod
    def head_flops_of(cls, shapes: Mapping[str, Sequence[int]]) -> int:
        # a subtraction, a multiply and an add per reference frame and feature
        return 3 * math.prod(shapes[FEATURES])


# a campaign's nominal frames: 10 runs of 1,000 frames (50 s at 20 fps)
BENCH_REFERENCE_FRAMES = 10_000
BENCH_CASES = (
    BenchCase("feature_knn", FeatureKnnConfig(), size=BENCH_REFERENCE_FRAMES, quick=True),
)
CONFIG = FeatureKnnConfig
SCORER = FeatureKnnScorer
