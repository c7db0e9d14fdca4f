"""MC-Dropout (Gal and Ghahramani 2016): the variance of S stochastic forward passes.

Score of a frame: the population variance (ddof=0, as the upstream online code) of the S
steering predictions made with dropout kept active; higher = more uncertain.

The layers before the first dropout (conv1 and its activation) are computed once per frame and
shared by the S samples. Every sample of every frame draws fresh dropout masks, as in the
published method. The masks come from a generator seeded per frame from ``(seed, frame index)``,
so a frame's score does not depend on the batch size or on which machine scored it, and the
masks are drawn as raw 31-bit integers compared with ``rate * 2**31`` (about twice as fast on CPU
as ``torch.nn.functional.dropout``, which draws one Bernoulli variate at a time; drop rate exact
to 2**-31). The inverted-dropout scale is folded into the next layer's weights, so applying a
mask is one in-place pass.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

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
    sample_statistics,
)
from workbench.scoring.seeding import frame_generator

DEFAULT_MODEL = "sample_logs/models/dave2-mcd.safetensors"
TRAIN_HINT = "workbench train dave2 ... --dropout 0.1 (see docs/models.md)"


@dataclass(frozen=True)
class MCDropoutConfig:
    """Configuration of the ``mc_dropout`` scorer.

    Attributes:
        model: DAVE-2 checkpoint with dropout (relative paths: ``workbench.resources``).
        samples: S, the number of stochastic forward passes per frame (the paper: 2 ... 128).
        rate: dropout rate at inference; None = the rate the model was trained with.
        seed: seed of the dropout masks (with the frame index).
        ddof: delta degrees of freedom of the variance (0 = population variance).
        max_rows: frames x samples computed at once (bounds memory and keeps the
            activations in cache: small chunks measured fastest; does not change results).
    """

    model: str = DEFAULT_MODEL
    samples: int = 32
    rate: float | None = None
    seed: int = 0
    ddof: int = 0
    max_rows: int = 32

    def __post_init__(self) -> None:
        if self.samples < 2:
            raise ConfigError(f"mc_dropout: samples must be >= 2, got {self.samples}")
        if self.rate is not None and not 0.0 <= self.rate < 1.0:
            raise ConfigError(f"mc_dropout: rate must be in [0, 1), got {self.rate}")
        if self.ddof not in (0, 1):
            raise ConfigError(f"mc_dropout: ddof must be 0 or 1, got {self.ddof}")
        if self.max_rows < 1:
            raise ConfigError(f"mc_dropout: max_rows must be >= 1, got {self.max_rows}")

    def default_label(self) -> str:
        return f"mcd_s{self.samples}"


class PerFrameDropout(nn.Module):
    """Dropout whose masks come from one generator per frame (``rows_per_frame`` rows each).

    It only zeroes: the inverted-dropout scale 1 / (1 - rate) is folded into the weights of the
    layer after each dropout (see :class:`MCDropoutScorer`), which saves two passes over every
    activation. It works in place on activations that nothing else reads.
    """

    def __init__(self, rate: float) -> None:
        super().__init__()
        self.rate = float(rate)
        self.threshold = int(round(self.rate * 2**31))
        self.scale = 1.0 / (1.0 - self.rate)
        self.generators: list[torch.Generator] = []
        self.rows_per_frame = 1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.rate == 0.0:
            return x
        bits = torch.empty_like(x, dtype=torch.int32)
        step = self.rows_per_frame
        for i, generator in enumerate(self.generators):
            # default random_ on int32 draws uniformly from [0, 2**31 - 1]
            bits[i * step : (i + 1) * step].random_(generator=generator)
        return x.masked_fill_(bits < self.threshold, 0.0)


class MCDropoutScorer(SingleCheckpointScorer):
    """MC-Dropout over a DAVE-2 with dropout after every hidden layer.

    Args:
        config: the configuration.
        model: a :class:`~workbench.models.dave2.Dave2`; its weights are used, its dropout
            module replaced by :class:`PerFrameDropout` at ``config.rate`` (or the model's rate).
    """

    architecture = "dave2"
    model_description = "MC-Dropout DAVE-2 checkpoint"
    train_hint = TRAIN_HINT

    name = "mc_dropout"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: MCDropoutConfig, model: nn.Module) -> None:
        from workbench.models.dave2 import Dave2

        if not isinstance(model, Dave2):
            raise ModelError(f"mc_dropout needs a DAVE-2 model, got {type(model).__name__}")
        rate = model.config.dropout_rate if config.rate is None else config.rate
        if config.rate is None and rate == 0.0:
            raise ModelError(
                f"{config.model}: this DAVE-2 was trained without dropout, so MC-Dropout has no "
                "randomness; use a dropout model or set rate=..."
            )
        self.config = config
        self.rate = rate
        self.model = model.eval()
        self.model.requires_grad_(False)
        self.dropout = PerFrameDropout(rate)
        self.model.dropout = self.dropout
        if isinstance(self.model.act, nn.ReLU):
            self.model.act = nn.ReLU(inplace=True)
        if rate > 0:
            # every layer after a dropout reads scaled activations: scale its weights instead
            from workbench.models.dave2 import CONV_LAYERS, DENSE_LAYERS

            with torch.no_grad():
                for name in CONV_LAYERS[1:] + DENSE_LAYERS:
                    getattr(self.model, name).weight.mul_(self.dropout.scale)
        self._next_frame = 0

    @classmethod
    def with_random_weights(cls, config: MCDropoutConfig) -> MCDropoutScorer:
        """The scorer on a randomly initialised DAVE-2 trained-with rate 0.1 (benchmarks;
        ``config.rate`` overrides it as for a checkpoint)."""
        from workbench.models.dave2 import Dave2, Dave2Config

        return cls(config, Dave2(Dave2Config(dropout_rate=0.1)))

    def reset(self) -> None:
        self._next_frame = 0

    def predictions(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` uint8 -> ``(B, S)`` steering predictions with dropout active."""
        from workbench.models.preprocessing import preprocess_batch

        frames = check_frames(frames)
        samples = self.config.samples
        per_chunk = max(1, self.config.max_rows // samples)
        out = np.empty((len(frames), samples), dtype=np.float64)
        self.dropout.rows_per_frame = samples
        with torch.inference_mode():
            x = preprocess_batch(frames)
            for start in range(0, len(frames), per_chunk):
                chunk = x[start : start + per_chunk]
                n = len(chunk)
                self.dropout.generators = [
                    frame_generator(self.config.seed, self._next_frame + start + i)
                    for i in range(n)
                ]
                # conv1 has no dropout before it: compute it once and share it by the S samples
                shared = self.model.act(self.model.conv1(chunk))
                h = self.dropout(shared.repeat_interleave(samples, dim=0))
                y = self.model.fc4(self.model.hidden(h, start=1))
                out[start : start + n] = y.reshape(n, samples).double().numpy()
        self._next_frame += len(frames)
        return out

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: variance (score), mean, std of the S predictions; n_samples = S."""
        return {MAIN_OUTPUT: sample_statistics(self.predictions(frames), ddof=self.config.ddof)}

    def flops_per_frame(self) -> int:
        from workbench.scoring.cost import dave2_flops, dave2_layer_flops

        return dave2_layer_flops()["conv1"] + self.config.samples * dave2_flops(skip=("conv1",))


BENCH_CASES = (
    BenchCase("mcd_s8", MCDropoutConfig(samples=8), size=8, full=False, quick=True),
    *(BenchCase(f"mcd_s{n}", MCDropoutConfig(samples=n), size=n) for n in (32, 64, 128)),
)
CONFIG = MCDropoutConfig
SCORER = MCDropoutScorer
