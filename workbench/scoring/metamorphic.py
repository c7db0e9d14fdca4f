"""Metamorphic consistency of the driving model (MarMot, Stocco et al., TOSEM 2024).

The steering is predicted on the frame and on transformed copies whose expected steering is
known, all in one forward pass of ``(1 + relations) x B`` frames:

- ``mirror``: the frame mirrored left-right should be steered the other way (``-y``): the
  simulator's road is symmetric about its dashed centre line, which the car follows;
- ``darken``: the frame with its RGB scaled by ``1 - darken`` should be steered the same (``y``):
  dimmer light does not move the road. The scaling is done on the network's YUV input (YUV is
  linear in RGB, so it is the same image before rounding to uint8, and needs no second colour
  conversion); a brighter copy would clip at 255.

Score of a frame: the mean over the relations of the squared violation,
``((y + y_mirror)^2 + (y - y_dark)^2) / 2`` with both relations on (steering units squared, the
scale of a variance). A network that has learnt the road answers both alike on nominal frames;
where it sees something it has not learnt, the copies disagree.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from workbench.errors import ConfigError, ModelError
from workbench.scoring.base import (
    MAIN_OUTPUT,
    BenchCase,
    FrameScores,
    SingleCheckpointScorer,
    check_frames,
)
from workbench.scoring.layout import frozen_channels_last
from workbench.scoring.single_pass import DEFAULT_DRIVER

TRAIN_HINT = "workbench train dave2 ... (see docs/models.md)"
# per YUV channel of the network input v = c / 127.5 - 1: scaling RGB by a scales Y by a and
# U, V about 128 (cv2's offset), so v' = a v + (a - 1) for Y and v' = a v + (1 - a) / 255 for U, V
_U_V_OFFSET = 1.0 / 255.0


@dataclass(frozen=True)
class MetamorphicConfig:
    """Configuration of the ``metamorphic`` scorer.

    Attributes:
        model: the DAVE-2 checkpoint that is checked (the shipped DE5's first member).
        mirror: use the mirror relation.
        darken: scale the frame's RGB by ``1 - darken`` for the brightness relation (0 = off;
            0.2, a cloud over the sun, by default).
        max_rows: network rows computed at once, frames x (1 + relations), as deep_ensemble
            counts frames x members (bounds memory; does not change results). 48 rows (16
            frames with both relations): at 96 rows the pass took 4.3x a DAVE-2 pass of 64
            frames in CPU time, at 48 rows 2.4x (1 thread, batch 64; bench_single_pass.py),
            its activations no longer fitting the caches.
    """

    model: str = DEFAULT_DRIVER
    mirror: bool = True
    darken: float = 0.2
    max_rows: int = 48

    def __post_init__(self) -> None:
        if not 0.0 <= self.darken < 1.0:
            raise ConfigError(f"metamorphic: darken must be in [0, 1), got {self.darken}")
        if not self.mirror and self.darken == 0.0:
            raise ConfigError("metamorphic: no relation (mirror=false and darken=0)")
        if self.max_rows < 1:
            raise ConfigError(f"metamorphic: max_rows must be >= 1, got {self.max_rows}")

    @property
    def relations(self) -> int:
        return int(self.mirror) + int(self.darken > 0)

    def default_label(self) -> str:
        return "metamorphic"


def darken_network_input(x: torch.Tensor, darken: float) -> torch.Tensor:
    """``(B, 3, H, W)`` YUV network input -> that of the same frames with RGB x (1 - darken)."""
    scale = 1.0 - darken
    offset = torch.tensor([scale - 1.0, darken * _U_V_OFFSET, darken * _U_V_OFFSET])
    return x * scale + offset.view(1, 3, 1, 1)


def transformed_batch(x: torch.Tensor, config: MetamorphicConfig) -> torch.Tensor:
    """The frames followed by each relation's copies: ``((1 + relations) x B, 3, H, W)``."""
    parts = [x]
    if config.mirror:
        parts.append(torch.flip(x, dims=(3,)))
    if config.darken > 0:
        parts.append(darken_network_input(x, config.darken))
    return torch.cat(parts)


def violations(predictions: torch.Tensor, config: MetamorphicConfig) -> torch.Tensor:
    """``((1 + relations), B)`` predictions -> ``(relations, B)`` violations of the relations."""
    y = predictions[0]
    rows, index = [], 1
    if config.mirror:
        rows.append(y + predictions[index])  # expected: y_mirror = -y
        index += 1
    if config.darken > 0:
        rows.append(y - predictions[index])  # expected: y_dark = y
    return torch.stack(rows)


class MetamorphicScorer(SingleCheckpointScorer):
    """Mean squared violation of MarMot-style metamorphic relations."""

    architecture = "dave2"
    model_description = "DAVE-2 checkpoint"
    train_hint = TRAIN_HINT

    name = "metamorphic"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: MetamorphicConfig, model: nn.Module) -> None:
        from workbench.models.dave2 import Dave2

        if not isinstance(model, Dave2):
            raise ModelError(f"metamorphic needs a DAVE-2, got {type(model).__name__}")
        self.config = config
        self.model = frozen_channels_last(model)

    @classmethod
    def with_random_weights(cls, config: MetamorphicConfig) -> MetamorphicScorer:
        from workbench.models.dave2 import Dave2

        return cls(config, Dave2())

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: the mean squared violation (score) and the steering on the frame (mean)."""
        from workbench.models.preprocessing import preprocess_batch

        frames = check_frames(frames)
        copies = 1 + self.config.relations
        per_chunk = max(1, self.config.max_rows // copies)
        score = np.empty(len(frames), dtype=np.float64)
        steering = np.empty(len(frames), dtype=np.float64)
        with torch.inference_mode():
            x = preprocess_batch(frames)
            for start in range(0, len(frames), per_chunk):
                chunk = transformed_batch(x[start : start + per_chunk], self.config)
                y = self.model(chunk.contiguous(memory_format=torch.channels_last))
                y = y[:, 0].double().reshape(copies, -1)
                end = start + y.shape[1]
                score[start:end] = violations(y, self.config).square().mean(dim=0).numpy()
                steering[start:end] = y[0].numpy()
        return {MAIN_OUTPUT: FrameScores(score=score, mean=steering)}

    @classmethod
    def estimated_flops(cls, config: MetamorphicConfig, root: Path | None = None) -> int:
        """FLOPs per frame from the config alone: the frame and each relation's copy."""
        from workbench.scoring.cost import dave2_flops

        return (1 + config.relations) * dave2_flops()

    def flops_per_frame(self) -> int:
        return self.estimated_flops(self.config)


BENCH_CASES = (BenchCase("metamorphic", MetamorphicConfig(), size=3, quick=True),)
CONFIG = MetamorphicConfig
SCORER = MetamorphicScorer
