"""Last-layer Laplace approximation of the driving model: predictive variance at one pass.

Score of a frame: the variance of the steering under the Laplace posterior of DAVE-2's last
linear layer (:mod:`workbench.models.laplace`), ``J(x) Sigma J(x)^T`` with ``J = [phi(x), 1]``
the penultimate features: the part of the predictive variance that depends on the frame. The
likelihood's noise variance (fitted, in the card) is the same for every frame, so it is left
out: added, it would only shift every score and the distribution the thresholds are fitted to.
The posterior is fitted on nominal frames by ``workbench train laplace``; the file holds the
driving model (the shipped DE5's first member by default) and the covariance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from workbench.errors import ConfigError
from workbench.resources import LAPLACE_MODEL
from workbench.scoring.base import MAIN_OUTPUT, BenchCase, FrameScores
from workbench.scoring.single_pass import FittedHeadScorer

DEFAULT_MODEL = LAPLACE_MODEL
TRAIN_HINT = "workbench train laplace NOMINAL.mcap"
COVARIANCE = "covariance"


@dataclass(frozen=True)
class LaplaceConfig:
    """Configuration of the ``laplace`` scorer.

    Attributes:
        model: the file ``workbench train laplace`` wrote (relative paths:
            ``workbench.resources``).
        max_rows: frames computed at once (bounds memory; does not change results).
    """

    model: str = DEFAULT_MODEL
    max_rows: int = 64

    def __post_init__(self) -> None:
        if self.max_rows < 1:
            raise ConfigError(f"laplace: max_rows must be >= 1, got {self.max_rows}")

    def default_label(self) -> str:
        return "laplace"


class LaplaceScorer(FittedHeadScorer):
    """Predictive variance of the steering under a last-layer Laplace posterior."""

    architecture = "laplace"
    head_tensors = (COVARIANCE,)
    model_description = "last-layer Laplace approximation"
    train_hint = TRAIN_HINT

    name = "laplace"
    outputs = (MAIN_OUTPUT,)

    def __init__(
        self,
        config: LaplaceConfig,
        driver: nn.Module,
        head: dict[str, torch.Tensor],
        card: dict[str, Any],
    ) -> None:
        from workbench.models.features import FEATURE_LAYERS, PENULTIMATE

        self.config = config
        self._set_driver(driver, PENULTIMATE)
        covariance = head[COVARIANCE].double().numpy()
        size = FEATURE_LAYERS[PENULTIMATE] + 1
        if covariance.shape != (size, size):
            raise ConfigError(
                f"laplace: covariance of shape {covariance.shape}, expected ({size}, {size})"
            )
        self.head = head
        self.covariance = covariance
        self.card = card

    @classmethod
    def with_random_weights(cls, config: LaplaceConfig) -> LaplaceScorer:
        """A random DAVE-2 with a random positive-definite covariance (benchmarks)."""
        from workbench.models.dave2 import Dave2

        factor = torch.randn(11, 11, dtype=torch.float64)
        covariance = factor @ factor.T / 11 + 1e-3 * torch.eye(11, dtype=torch.float64)
        return cls(config, Dave2(), {COVARIANCE: covariance}, {})

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: the predictive variance (score, variance, std) and the MAP steering."""
        from workbench.models.laplace import functional_variance

        steering, features = self.steering_and_features(frames)
        variance = functional_variance(features.double().numpy(), self.covariance)
        return {
            MAIN_OUTPUT: FrameScores(
                score=variance, mean=steering, variance=variance, std=np.sqrt(variance)
            )
        }

    @classmethod
    def head_flops_of(cls, shapes: Mapping[str, Sequence[int]]) -> int:
        size = shapes[COVARIANCE][0]
        return 2 * size * size + 2 * size


BENCH_CASES = (BenchCase("laplace", LaplaceConfig(), quick=True),)
CONFIG = LaplaceConfig
SCORER = LaplaceScorer
