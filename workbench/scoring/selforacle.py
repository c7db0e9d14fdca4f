"""SelfOracle (Stocco et al., ICSE 2020) baseline: the reconstruction error of a VAE.

Score of a frame: the mean squared error between the frame (80x160 RGB in [0, 1]) and the VAE's
reconstruction of it; higher = less like the nominal frames the VAE was trained on. The model is
:class:`workbench.models.selforacle.SelfOracleVAE`, trained by ``workbench train selforacle``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from workbench.errors import ConfigError, ModelError
from workbench.resources import SELFORACLE_MODEL
from workbench.scoring.base import (
    MAIN_OUTPUT,
    BenchCase,
    FrameScores,
    SingleCheckpointScorer,
    check_frames,
)

# the VAE's home (workbench.resources): where `workbench train selforacle` writes by default
DEFAULT_MODEL = SELFORACLE_MODEL
TRAIN_HINT = "workbench train selforacle NOMINAL.mcap"
MODEL_HINT = (
    f"`{TRAIN_HINT}` writes it to {DEFAULT_MODEL} of the current folder, where the default "
    "scorer looks; or name one with selforacle:model=PATH (the demo trains one into "
    "DEMO_OUT/models/selforacle.safetensors)"
)


@dataclass(frozen=True)
class SelfOracleScorerConfig:
    """Configuration of the ``selforacle`` scorer.

    Attributes:
        model: SelfOracle VAE checkpoint (relative paths: ``workbench.resources``).
        max_rows: frames computed at once (bounds memory; does not change results).
    """

    model: str = DEFAULT_MODEL
    max_rows: int = 64

    def __post_init__(self) -> None:
        if self.max_rows < 1:
            raise ConfigError(f"selforacle: max_rows must be >= 1, got {self.max_rows}")

    def default_label(self) -> str:
        return "selforacle"


class SelfOracleScorer(SingleCheckpointScorer):
    """Per-frame reconstruction MSE of a SelfOracle VAE."""

    architecture = "selforacle"
    model_description = "SelfOracle VAE"
    train_hint = TRAIN_HINT
    model_hint = MODEL_HINT

    name = "selforacle"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: SelfOracleScorerConfig, model: nn.Module) -> None:
        from workbench.models.selforacle import SelfOracleVAE

        if not isinstance(model, SelfOracleVAE):
            raise ModelError(f"selforacle needs a SelfOracle VAE, got {type(model).__name__}")
        self.config = config
        self.model = model.eval().requires_grad_(False)

    @classmethod
    def with_random_weights(cls, config: SelfOracleScorerConfig) -> SelfOracleScorer:
        """The scorer on a randomly initialised VAE of the default size (benchmarks)."""
        from workbench.models.selforacle import SelfOracleVAE

        return cls(config, SelfOracleVAE())

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: the reconstruction MSE."""
        from workbench.models.selforacle import preprocess_selforacle

        frames = check_frames(frames)
        out = np.empty(len(frames), dtype=np.float64)
        with torch.inference_mode():
            for start in range(0, len(frames), self.config.max_rows):
                x = preprocess_selforacle(frames[start : start + self.config.max_rows])
                out[start : start + len(x)] = self.model.reconstruction_error(x).double().numpy()
        return {MAIN_OUTPUT: FrameScores(score=out)}

    @classmethod
    def estimated_flops(cls, config: SelfOracleScorerConfig, root: Path | None) -> int:
        """FLOPs per frame from the checkpoint's tensor shapes (its header; nothing loaded)."""
        from workbench.models.checkpoints import tensor_shapes

        return weight_flops(tensor_shapes(cls.checkpoint(config, root)))

    def flops_per_frame(self) -> int:
        return weight_flops({name: p.shape for name, p in self.model.named_parameters()})


def weight_flops(shapes: Mapping[str, Sequence[int]]) -> int:
    """A dense network's FLOPs per input: a multiply-add per weight (its biases left out)."""
    return 2 * sum(math.prod(shape) for name, shape in shapes.items() if name.endswith("weight"))


BENCH_CASES = (BenchCase("selforacle", SelfOracleScorerConfig(), quick=True),)
CONFIG = SelfOracleScorerConfig
SCORER = SelfOracleScorer
