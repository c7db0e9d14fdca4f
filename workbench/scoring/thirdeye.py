"""ThirdEye (Stocco et al., TOSEM 2022) baseline: scores from the driving model's attention maps.

The attention map of a frame is the SmoothGrad saliency of DAVE-2's steering output (as the
``tf-keras-vis`` ``Saliency(..., smooth_samples=20, smooth_noise=0.2)`` call of the replication
package): the gradient of the steering with respect to the input, averaged over 20 copies of the
input with Gaussian noise of standard deviation 0.2 x (max - min) of that input; then its absolute
value, the maximum over colour channels, and a min-max normalisation to [0, 1].

Two outputs, higher = more anomalous:

- ``avg``: the mean of the attention map;
- ``avg_grad``: the mean absolute difference between the map and the previous frame's map
  (0 for the first frame of a log; the scorer carries the previous map between batches, so
  :meth:`ThirdEyeScorer.reset` must be called at the start of every log).

The noise comes from a generator seeded per frame from ``(seed, frame index)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from workbench.errors import ConfigError, ModelError
from workbench.scoring.base import BenchCase, FrameScores, SingleCheckpointScorer, check_frames
from workbench.scoring.seeding import frame_generator

DEFAULT_MODEL = "sample_logs/models/dave2-de5/member_00.safetensors"
TRAIN_HINT = "workbench train dave2 ... --members 5 (see docs/models.md)"
AVG, AVG_GRAD = "avg", "avg_grad"
_EPSILON = 1e-7  # as tf-keras-vis' normalize (K.epsilon())


@dataclass(frozen=True)
class ThirdEyeConfig:
    """Configuration of the ``thirdeye`` scorer.

    Attributes:
        model: the DAVE-2 checkpoint whose attention is watched (relative to the repository root).
        smooth_samples: noisy copies per frame (20 as upstream).
        smooth_noise: noise standard deviation as a fraction of the input's range (0.2 as upstream).
        seed: seed of the noise (with the frame index).
        maps: also return the attention maps (for the ``/attention/<label>`` image channel).
        max_rows: frames x samples computed at once (bounds memory and keeps the
            activations in cache: small chunks measured fastest; does not change results).
    """

    model: str = DEFAULT_MODEL
    smooth_samples: int = 20
    smooth_noise: float = 0.2
    seed: int = 0
    maps: bool = False
    max_rows: int = 40

    def __post_init__(self) -> None:
        if self.smooth_samples < 1:
            raise ConfigError(f"thirdeye: smooth_samples must be >= 1, got {self.smooth_samples}")
        if self.smooth_noise < 0:
            raise ConfigError(f"thirdeye: smooth_noise must be >= 0, got {self.smooth_noise}")
        if self.max_rows < 1:
            raise ConfigError(f"thirdeye: max_rows must be >= 1, got {self.max_rows}")

    def default_label(self) -> str:
        return "thirdeye"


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
        # eval(): dropout off, the attention of the deterministic network
        self.model = model.eval().requires_grad_(False)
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
        from workbench.models.preprocessing import preprocess_batch

        frames = check_frames(frames)
        samples = self.config.smooth_samples
        per_chunk = max(1, self.config.max_rows // samples)
        x = preprocess_batch(frames)
        maps = np.empty((len(frames), x.shape[2], x.shape[3]), dtype=np.float32)
        for start in range(0, len(frames), per_chunk):
            chunk = x[start : start + per_chunk]
            n = len(chunk)
            spread = (
                chunk.amax(dim=(1, 2, 3)) - chunk.amin(dim=(1, 2, 3))
            ) * self.config.smooth_noise
            noise = torch.empty((n, samples) + tuple(chunk.shape[1:]))
            for i in range(n):
                noise[i].normal_(
                    generator=frame_generator(self.config.seed, self._next_frame + start + i)
                )
            noisy = (chunk[:, None] + noise * spread[:, None, None, None, None]).reshape(
                (n * samples,) + tuple(chunk.shape[1:])
            )
            noisy.requires_grad_(True)
            with torch.enable_grad():
                steering = self.model(noisy)
                (grads,) = torch.autograd.grad(steering.sum(), noisy)
            mean_grad = grads.reshape((n, samples) + tuple(chunk.shape[1:])).mean(dim=1)
            saliency = mean_grad.abs().amax(dim=1)  # (n, 80, 160): max over colour channels
            low = saliency.amin(dim=(1, 2), keepdim=True)
            high = saliency.amax(dim=(1, 2), keepdim=True)
            maps[start : start + n] = ((saliency - low) / (high - low + _EPSILON)).numpy()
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

    def flops_per_frame(self) -> int:
        from workbench.scoring.cost import dave2_flops

        # forward + backward to the input (no weight gradients) of each noisy copy
        return 2 * self.config.smooth_samples * dave2_flops()


BENCH_CASES = (
    BenchCase("thirdeye", ThirdEyeConfig(smooth_samples=20), size=20),
    BenchCase("thirdeye", ThirdEyeConfig(smooth_samples=4), size=4, full=False, quick=True),
)
CONFIG = ThirdEyeConfig
SCORER = ThirdEyeScorer
