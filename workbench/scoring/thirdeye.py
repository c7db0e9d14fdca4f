"""ThirdEye (Stocco et al., TOSEM 2022) baseline: scores from the driving model's attention maps.

The attention map of a frame is the SmoothGrad saliency of DAVE-2's steering output, computed as
the replication package's ``Saliency(model)(score, x, smooth_samples=20, smooth_noise=0.2)`` call
of tf-keras-vis 0.8.0 computes it (``scripts/heatmap.py``; tf-keras-vis ``saliency.py``):

1. 20 noisy copies of the input, Gaussian noise of standard deviation 0.2 x (max - min) of that
   input (over height, width and channels);
2. the gradient of the steering with respect to each noisy copy, in pixel units (upstream's
   model scales its 0-255 input with ``x / 127.5 - 1`` inside, so its gradients are those of
   the scaled input divided by 127.5);
3. the absolute value of **each** gradient (tf-keras-vis' default ``gradient_modifier``), then
   the mean over the 20 copies;
4. the maximum over colour channels and a min-max normalisation to [0, 1] with tf-keras-vis'
   epsilon 1e-7 (``normalize``).

What is fed to the network (``input``):

- ``upstream`` (default): what the replication package feeds the saliency: the whole camera
  frame (no crop) resized to 80x160, RGB (not YUV), scaled as the network's input;
- ``model``: the network's own input (cropped, resized, YUV; :mod:`workbench.models.preprocessing`),
  i.e. the attention of the model on what it drives with.

Two outputs, higher = more anomalous:

- ``avg``: the mean of the attention map;
- ``avg_grad``: the mean absolute difference between the map and the previous frame's map
  (0 for the first frame of a log; the scorer carries the previous map between batches, so
  :meth:`ThirdEyeScorer.reset` must be called at the start of every log).

The noise of frame *i* is drawn from a generator seeded from ``(seed, i)``
(:func:`smoothgrad_noise`), so a frame's map does not depend on the batch size. All noisy copies
of a chunk of frames go through the network as one ``(frames x samples)`` batch, one forward and
one backward pass, channels-last (measured fastest here, see ``docs/scoring.md``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from workbench.errors import ConfigError, ModelError
from workbench.scoring.base import BenchCase, FrameScores, SingleCheckpointScorer, check_frames
from workbench.scoring.layout import frozen_channels_last
from workbench.scoring.seeding import frame_generator

DEFAULT_MODEL = "sample_logs/models/dave2-de5/member_00.safetensors"
TRAIN_HINT = "workbench train dave2 ... --members 5 (see docs/models.md)"
AVG, AVG_GRAD = "avg", "avg_grad"
INPUTS = ("upstream", "model")
EPSILON = 1e-7  # as tf-keras-vis' normalize (K.epsilon())
PIXEL_SCALE = 127.5  # network input = pixel / 127.5 - 1: d/d(pixel) = d/d(input) / 127.5


@dataclass(frozen=True)
class ThirdEyeConfig:
    """Configuration of the ``thirdeye`` scorer.

    Attributes:
        model: the DAVE-2 checkpoint whose attention is watched (relative paths:
            ``workbench.resources``).
        input: ``upstream`` (the whole frame resized, RGB, as the replication package) or
            ``model`` (the network's cropped YUV input).
        smooth_samples: noisy copies per frame (20 as upstream).
        smooth_noise: noise standard deviation as a fraction of the input's range (0.2 as upstream).
        seed: seed of the noise (with the frame index).
        maps: also return the attention maps (for the ``/attention/<label>`` image channel).
        max_rows: at most this many noisy copies (frames x samples) per forward/backward pass,
            in whole frames (at least one); 0 = the whole batch in one pass. Bounds memory and
            keeps activations in cache: 4 frames' 20 copies per pass measured fastest here
            (docs/scoring.md). Does not change results beyond float rounding.
    """

    model: str = DEFAULT_MODEL
    input: str = "upstream"
    smooth_samples: int = 20
    smooth_noise: float = 0.2
    seed: int = 0
    maps: bool = False
    max_rows: int = 80

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise ConfigError(
                f"thirdeye: input must be one of {', '.join(INPUTS)}, got '{self.input}'"
            )
        if self.smooth_samples < 1:
            raise ConfigError(f"thirdeye: smooth_samples must be >= 1, got {self.smooth_samples}")
        if self.smooth_noise < 0:
            raise ConfigError(f"thirdeye: smooth_noise must be >= 0, got {self.smooth_noise}")
        if self.max_rows < 0:
            raise ConfigError(f"thirdeye: max_rows must be >= 0, got {self.max_rows}")

    def default_label(self) -> str:
        return "thirdeye"


def saliency_inputs(frames: np.ndarray, kind: str) -> torch.Tensor:
    """``(B, H, W, 3)`` RGB uint8 -> ``(B, 80, 160, 3)`` float32 in [-1, 1], channels last.

    ``kind`` is ``upstream`` (the whole frame resized, RGB, scaled as the network's input) or
    ``model`` (DAVE-2's own input: cropped, resized, YUV).
    """
    from workbench.models.preprocessing import preprocess_frame, resize_whole_frame

    if kind == "model":
        return torch.from_numpy(np.stack([preprocess_frame(f) for f in frames]))
    small = np.stack([resize_whole_frame(f) for f in frames])
    return torch.from_numpy(small.astype(np.float32) * (1.0 / PIXEL_SCALE) - 1.0)


def smoothgrad_noise(out: torch.Tensor, seed: int, frame: int) -> torch.Tensor:
    """Fill ``out`` (a contiguous ``(samples, H, W, C)`` float32 tensor, channels last) with the
    standard normal noise of frame ``frame``, from a generator seeded from ``(seed, frame)``
    alone; returns ``out``."""
    return out.normal_(generator=frame_generator(seed, frame))


class _StrideTwoConvFunction(torch.autograd.Function):
    """A stride-2 convolution whose input gradient is that of a stride-1 convolution on the
    space-to-depth grid (see :class:`StrideTwoConv`); weights get no gradient."""

    @staticmethod
    def forward(ctx, x, conv: StrideTwoConv):  # type: ignore[override]
        ctx.conv = conv
        ctx.input_shape = x.shape
        return F.conv2d(x, conv.weight, conv.bias, stride=2)

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        n, channels, height, width = ctx.input_shape
        kernel = ctx.conv.grid_kernel
        grid = torch.empty(  # only its shape and layout matter: no weight gradient is asked for
            (n, kernel.shape[1], height // 2, width // 2), memory_format=torch.channels_last
        )
        (phases, _, _) = torch.ops.aten.convolution_backward(
            grad, grid, kernel, None, (1, 1), (0, 0), (1, 1), False, (0, 0), 1, (True, False, False)
        )
        # (n, 4C, H/2, W/2), channel (dy, dx, c) -> (n, H, W, C) -> an NCHW view, channels last
        pixels = phases.permute(0, 2, 3, 1).reshape(n, height // 2, width // 2, 2, 2, channels)
        pixels = pixels.permute(0, 1, 3, 2, 4, 5).reshape(n, height, width, channels)
        return pixels.permute(0, 3, 1, 2), None


class StrideTwoConv(nn.Module):
    """``conv`` (stride 2, no padding: DAVE-2's conv1), with a faster input gradient.

    On the space-to-depth grid (pixel (2q + dy, 2p + dx, c) -> cell (q, p), channel (dy, dx, c))
    the stride-2 k x k convolution is a stride-1 ceil(k/2)-square convolution from 4C channels,
    with the taps (2a + dy, 2b + dx) of the kernel (zero beyond k). The forward pass stays the
    plain convolution; the input gradient is taken through the grid's convolution and
    interleaved back: oneDNN computes the input gradient of a strided convolution onto 3
    channels at a fraction of its speed elsewhere (measured in docs/scoring.md).
    """

    def __init__(self, conv: nn.Conv2d) -> None:
        super().__init__()
        if conv.stride != (2, 2) or conv.padding != (0, 0) or conv.groups != 1:
            raise ModelError("StrideTwoConv takes a stride-2 convolution without padding")
        if conv.dilation != (1, 1):
            raise ModelError("StrideTwoConv takes a convolution without dilation")
        self.weight, self.bias = conv.weight, conv.bias
        out_channels, channels, kh, kw = conv.weight.shape
        mh, mw = (kh + 1) // 2, (kw + 1) // 2
        padded = F.pad(conv.weight.detach(), (0, 2 * mw - kw, 0, 2 * mh - kh))
        # grid_kernel[o, (dy, dx, c), a, b] = weight[o, c, 2a + dy, 2b + dx]
        grid = padded.reshape(out_channels, channels, mh, 2, mw, 2).permute(0, 3, 5, 1, 2, 4)
        grid = grid.reshape(out_channels, 4 * channels, mh, mw)
        self.grid_kernel = grid.contiguous(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[2] % 2 or x.shape[3] % 2:
            return F.conv2d(x, self.weight, self.bias, stride=2)  # autograd's own gradient
        return _StrideTwoConvFunction.apply(x, self)


def input_gradients(model: nn.Module, inputs: torch.Tensor) -> torch.Tensor:
    """``(N, H, W, C)`` inputs -> ``(N, H, W, C)`` gradients of ``model``'s summed output: one
    forward and one backward pass over all N rows, fed channels-last (NCHW view of NHWC memory)."""
    leaf = inputs.permute(0, 3, 1, 2).detach().requires_grad_(True)
    with torch.enable_grad():
        (grads,) = torch.autograd.grad(model(leaf).sum(), leaf)
    return grads.permute(0, 2, 3, 1)


def smoothgrad_maps(
    model: nn.Module,
    inputs: torch.Tensor,
    noise: torch.Tensor,
    smooth_noise: float,
    pixel_scale: float = PIXEL_SCALE,
) -> np.ndarray:
    """SmoothGrad maps as tf-keras-vis 0.8 computes them (see the module docstring).

    Args:
        model: takes ``(N, C, H, W)``, returns ``(N, 1)``; gradients of its sum are taken.
        inputs: ``(B, H, W, C)`` clean network inputs.
        noise: ``(B, S, H, W, C)`` standard normal noise (overwritten: it becomes the noisy batch).
        smooth_noise: noise standard deviation as a fraction of each input's (max - min).
        pixel_scale: the network input is pixel / ``pixel_scale`` (+ offset): gradients are
            divided by it, so that they are in pixel units as upstream's.

    Returns:
        ``(B, H, W)`` float32 maps in [0, 1].
    """
    b, s = noise.shape[:2]
    flat = inputs.reshape(b, -1)
    spread = (flat.amax(dim=1) - flat.amin(dim=1)) * smooth_noise
    noisy = noise.mul_(spread.view(b, 1, 1, 1, 1)).add_(inputs[:, None])
    grads = input_gradients(model, noisy.view(b * s, *noise.shape[2:]))
    grads = grads.div_(pixel_scale).abs_().reshape(b, s, *noise.shape[2:])
    saliency = grads.mean(dim=1).amax(dim=-1)  # abs of each copy, mean, max over colour channels
    low = saliency.amin(dim=(1, 2), keepdim=True)
    high = saliency.amax(dim=(1, 2), keepdim=True)
    return ((saliency - low) / (high - low + EPSILON)).numpy()


class ThirdEyeScorer(SingleCheckpointScorer):
    """SmoothGrad attention-map scores of a DAVE-2 (``avg`` and ``avg_grad``)."""

    architecture = "dave2"
    model_description = "DAVE-2 checkpoint"
    train_hint = TRAIN_HINT

    name = "thirdeye"
    outputs = (AVG, AVG_GRAD)

    def __init__(self, config: ThirdEyeConfig, model: nn.Module) -> None:
        from workbench.models.dave2 import Dave2

        if not isinstance(model, Dave2):
            raise ModelError(f"thirdeye needs a DAVE-2 model, got {type(model).__name__}")
        self.config = config
        # eval(): dropout off, the attention of the deterministic network; a channels-last copy
        # (the caller's model keeps its layout)
        self.model = frozen_channels_last(copy.deepcopy(model))
        self.model.conv1 = StrideTwoConv(self.model.conv1)
        self._previous: np.ndarray | None = None
        self._next_frame = 0

    @classmethod
    def with_random_weights(cls, config: ThirdEyeConfig) -> ThirdEyeScorer:
        """The scorer on a randomly initialised DAVE-2 (benchmarks)."""
        from workbench.models.dave2 import Dave2

        return cls(config, Dave2())

    def reset(self) -> None:
        self._previous = None
        self._next_frame = 0

    def attention_maps(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` uint8 -> ``(B, 80, 160)`` float32 SmoothGrad maps in [0, 1]."""
        frames = check_frames(frames)
        config = self.config
        x = saliency_inputs(frames, config.input)
        maps = np.empty(x.shape[:3], dtype=np.float32)
        per_pass = max(1, config.max_rows // config.smooth_samples) if config.max_rows else len(x)
        first = self._next_frame
        for start in range(0, len(x), per_pass):
            chunk = x[start : start + per_pass]
            noise = torch.empty((len(chunk), config.smooth_samples, *x.shape[1:]))
            for row, frame in enumerate(range(first + start, first + start + len(chunk))):
                smoothgrad_noise(noise[row], config.seed, frame)
            maps[start : start + len(chunk)] = smoothgrad_maps(
                self.model, chunk, noise, config.smooth_noise
            )
        self._next_frame += len(frames)
        return maps

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: ``avg`` (mean of the map) and ``avg_grad`` (mean |map - previous map|)."""
        maps = self.attention_maps(frames)
        avg = maps.mean(axis=(1, 2), dtype=np.float64)
        avg_grad = np.empty(len(maps), dtype=np.float64)
        previous = self._previous
        for i, current in enumerate(maps):
            avg_grad[i] = (
                0.0
                if previous is None
                else float(np.mean(np.abs(current - previous), dtype=np.float64))
            )
            previous = current
        self._previous = previous.copy() if previous is not None else None
        return {
            AVG: FrameScores(score=avg, maps=maps if self.config.maps else None),
            AVG_GRAD: FrameScores(score=avg_grad),
        }

    @classmethod
    def estimated_flops(cls, config: ThirdEyeConfig, root: Path | None = None) -> int:
        """FLOPs per frame from the config alone."""
        from workbench.scoring.cost import dave2_flops

        # forward + backward to the input (no weight gradients) of each noisy copy
        return 2 * config.smooth_samples * dave2_flops()

    def flops_per_frame(self) -> int:
        return self.estimated_flops(self.config)


BENCH_CASES = (
    BenchCase("thirdeye", ThirdEyeConfig(smooth_samples=20), size=20),
    BenchCase("thirdeye", ThirdEyeConfig(smooth_samples=4), size=4, full=False, quick=True),
)
CONFIG = ThirdEyeConfig
SCORER = ThirdEyeScorer
