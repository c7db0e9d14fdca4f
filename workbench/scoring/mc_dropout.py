"""MC-Dropout (Gal and Ghahramani 2016): the variance of S stochastic forward passes.

Score of a frame: the population variance (ddof=0, as the upstream online code) of the S
steering predictions made with dropout kept active; higher = more uncertain.

The layers before the first dropout (conv1 and its activation) are computed once per frame and
shared by the S samples. Every sample of every frame draws fresh dropout masks, as in the
published method. Each frame's masks come from a random stream of its own, seeded from
``(seed, frame index)`` (:func:`workbench.scoring.seeding.frame_bit_generator`), so a frame's
score depends neither on the batch size nor on the machine that scored it. The masks are drawn
as 16-bit random integers (raw generator output, 0.4 ns per element here) and an element is
dropped when its integer is below ``round(rate * 65536)``: the drop rate is exact to 2**-17, and
drawing is about 15x faster than ``torch.nn.functional.dropout``'s one Bernoulli variate at a
time, which made mask drawing most of MC-Dropout's cost. The inverted-dropout scale is folded
into the next layer's weights, so applying a mask is one in-place pass (for conv1's shared
output, the copy to the S samples and the mask are one pass).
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
    sample_statistics,
)
from workbench.scoring.seeding import frame_bit_generator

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


MASK_LEVELS = 2**16  # masks are 16-bit random integers compared with a threshold


def drop_threshold(rate: float) -> int:
    """The 16-bit threshold of ``rate``: an element is dropped when its draw is below it.

    Raises:
        ConfigError: a rate above 0 too small (or too close to 1) for 16-bit masks.
    """
    threshold = round(rate * MASK_LEVELS)
    if rate > 0 and not 0 < threshold < MASK_LEVELS:
        raise ConfigError(
            f"mc_dropout: rate {rate} cannot be drawn with 16-bit masks "
            f"(use a rate in [{1 / MASK_LEVELS:.1e}, {1 - 1 / MASK_LEVELS:.6f}])"
        )
    return threshold


def frame_rows(x: torch.Tensor, frames: int) -> torch.Tensor:
    """``x`` as a ``(frames, -1)`` view of its memory, in memory order (NCHW or NHWC).

    The masks are drawn in this order, so they do not depend on how a layer computes."""
    if not x.is_contiguous() and x.dim() == 4:
        x = x.permute(0, 2, 3, 1)  # channels_last: its memory order is (N, H, W, C)
    if not x.is_contiguous():
        raise ValueError(f"dropout needs a dense activation, got strides {x.stride()}")
    return x.view(frames, -1)


class PerFrameDropout(nn.Module):
    """Dropout whose masks come from random streams of their own per frame and layer.

    Before a chunk of frames, :meth:`start` names the frames (``seed``, index of the first,
    count). The k-th call after it drops out the k-th dropout layer of the network: frame f's
    mask there is drawn from the stream ``(seed, f, k)``
    (:func:`~workbench.scoring.seeding.frame_bit_generator`), ``rows x features`` 16-bit
    integers in the activation's memory order. So a frame's masks depend on nothing but (seed,
    frame index, layer): not on the other frames of the batch nor on the chunking. It only
    zeroes: the inverted-dropout scale 1 / (1 - rate) is folded into the weights of the layer
    after each dropout (see :class:`MCDropoutScorer`), which saves two passes over every
    activation. It works in place on activations that nothing else reads.
    """

    def __init__(self, rate: float) -> None:
        super().__init__()
        self.threshold = drop_threshold(rate)
        self.rate = self.threshold / MASK_LEVELS  # the rate drawn, within 2**-17 of ``rate``
        self.scale = 1.0 / (1.0 - self.rate)
        self.seed = 0
        self.first_frame = 0
        self.frames = 1
        self.layer = 0

    def start(self, seed: int, first_frame: int, frames: int) -> None:
        """The next calls drop out the layers of frames ``first_frame ..+frames`` of ``seed``."""
        self.seed, self.first_frame, self.frames, self.layer = seed, first_frame, frames, 0

    def keep(self, per_frame: int) -> np.ndarray:
        """``(frames, per_frame)`` bool, True = keep: the masks of the next layer."""
        keep = np.empty((self.frames, per_frame), dtype=np.bool_)
        words = -(-per_frame // 4)  # random_raw gives 64 bits = four 16-bit draws (in the
        # machine's byte order: the same draws on every little-endian machine)
        for i, row in enumerate(keep):
            stream = frame_bit_generator(self.seed, self.first_frame + i, self.layer)
            draws = stream.random_raw(words).view(np.uint16)[:per_frame]
            np.greater_equal(draws, self.threshold, out=row)
        self.layer += 1
        return keep

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.threshold == 0:
            return x
        rows = frame_rows(x, self.frames).numpy()  # numpy's bool multiply measured 5x masked_fill_
        np.multiply(rows, self.keep(rows.shape[1]), out=rows)
        return x

    def expand(self, shared: torch.Tensor, samples: int) -> torch.Tensor:
        """``(frames, ...)`` -> ``(frames * samples, ...)``: each frame's activation copied to
        its ``samples`` rows and dropped out, in one pass (what repeating and then calling the
        module gives, with the same masks)."""
        if self.threshold == 0:
            return shared.repeat_interleave(samples, dim=0)
        rows = frame_rows(shared, self.frames).numpy()
        keep = self.keep(samples * rows.shape[1]).reshape(self.frames, samples, -1)
        out = torch.empty((self.frames, samples, rows.shape[1]))
        np.multiply(rows[:, None, :], keep, out=out.numpy())
        out = out.view(self.frames * samples, -1)
        if shared.dim() == 4 and not shared.is_contiguous():  # channels_last: (N, H, W, C) rows
            _, channels, height, width = shared.shape
            return out.view(-1, height, width, channels).permute(0, 3, 1, 2)
        return out.view(self.frames * samples, *shared.shape[1:])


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
        # channels_last (NHWC) convolutions measured 1.5x faster here at S x frames rows
        self.model.to(memory_format=torch.channels_last)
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
        with torch.inference_mode():
            x = preprocess_batch(frames).contiguous(memory_format=torch.channels_last)
            for start in range(0, len(frames), per_chunk):
                chunk = x[start : start + per_chunk]
                n = len(chunk)
                self.dropout.start(self.config.seed, self._next_frame + start, n)
                # conv1 has no dropout before it: compute it once and share it by the S samples
                shared = self.model.act(self.model.conv1(chunk))
                h = self.dropout.expand(shared, samples)
                y = self.model.fc4(self.model.hidden(h, start=1))
                out[start : start + n] = y.reshape(n, samples).double().numpy()
        self._next_frame += len(frames)
        return out

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: variance (score), mean, std of the S predictions; n_samples = S."""
        return {MAIN_OUTPUT: sample_statistics(self.predictions(frames), ddof=self.config.ddof)}

    @classmethod
    def estimated_flops(cls, config: MCDropoutConfig, root: Path | None = None) -> int:
        """FLOPs per frame from the config alone: conv1 once, the rest once per sample."""
        from workbench.scoring.cost import dave2_flops, dave2_layer_flops

        return dave2_layer_flops()["conv1"] + config.samples * dave2_flops(skip=("conv1",))

    def flops_per_frame(self) -> int:
        return self.estimated_flops(self.config)


BENCH_CASES = (
    BenchCase("mcd_s8", MCDropoutConfig(samples=8), size=8, full=False, quick=True),
    *(BenchCase(f"mcd_s{n}", MCDropoutConfig(samples=n), size=n) for n in (32, 64, 128)),
)
CONFIG = MCDropoutConfig
SCORER = MCDropoutScorer
