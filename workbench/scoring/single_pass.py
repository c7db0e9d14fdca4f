"""What the single-pass scorers share: one DAVE-2 forward pass that yields steering and features.

``laplace``, ``feature_knn`` and ``feature_mahalanobis`` read a file written by ``workbench
train laplace|feature-knn`` (:mod:`workbench.models.fitted_heads`: the driving model and what was
fitted on its features). :class:`FittedHeadScorer` finds and loads it and runs the pass;
each scorer turns the features into its score.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from workbench.errors import ModelError
from workbench.resources import SINGLE_PASS_DRIVER
from workbench.scoring.base import MAIN_OUTPUT, FrameScores, check_frames, model_file
from workbench.scoring.layout import frozen_channels_last

DEFAULT_DRIVER = SINGLE_PASS_DRIVER  # the shipped DE5's first member


class FittedHeadScorer:
    """A scorer on a fitted-head file (``config.model``): subclasses set the card's
    ``architecture``, the ``head_tensors`` it must hold, ``model_description`` and
    ``train_hint``, and implement ``__init__(config, driver, head, card)``."""

    architecture: ClassVar[str]
    head_tensors: ClassVar[tuple[str, ...]]
    model_description: ClassVar[str]
    train_hint: ClassVar[str]

    config: Any
    driver: nn.Module
    head: dict[str, torch.Tensor]
    layer: str

    @classmethod
    def checkpoint(cls, config: Any, root: Path | None) -> Path:
        """The file ``config.model`` names; a missing one says which command makes it."""
        hint = (
            f"`{cls.train_hint}` writes it to {type(config).model} of the current folder, where "
            f"the default scorer looks; or name one with {cls.name}:model=PATH"  # type: ignore[attr-defined]
        )
        found = model_file(config.model, root, cls.model_description, cls.train_hint, hint=hint)
        return found.with_suffix(".safetensors")

    @classmethod
    def from_files(cls, config: Any, root: Path | None) -> Any:
        from workbench.models.fitted_heads import load_fitted_head

        driver, head, card = load_fitted_head(
            cls.checkpoint(config, root), cls.architecture, cls.head_tensors
        )
        return cls(config, driver, head, card)  # type: ignore[call-arg]

    @classmethod
    def model_paths(cls, config: Any, root: Path | None) -> list[Path]:
        return [cls.checkpoint(config, root)]

    def _set_driver(self, driver: nn.Module, layer: str) -> None:
        from workbench.models.dave2 import Dave2
        from workbench.models.features import check_layer

        if not isinstance(driver, Dave2):
            raise ModelError(f"{self.architecture} needs a DAVE-2, got {type(driver).__name__}")
        self.layer = check_layer(layer, self.architecture)
        # channels_last convolutions are faster on CPU (as deep_ensemble measured)
        self.driver = frozen_channels_last(driver)

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def steering_and_features(self, frames: np.ndarray) -> tuple[np.ndarray, torch.Tensor]:
        """``(B, H, W, 3)`` uint8 -> (``(B,)`` steering, ``(B, D)`` float32 features)."""
        from workbench.models.features import forward_with_features
        from workbench.models.preprocessing import preprocess_batch

        frames = check_frames(frames)
        steering, features = [], []
        with torch.inference_mode():
            x = preprocess_batch(frames)
            for start in range(0, len(frames), self.config.max_rows):
                chunk = x[start : start + self.config.max_rows]
                y, h = forward_with_features(
                    self.driver, chunk.contiguous(memory_format=torch.channels_last), self.layer
                )
                steering.append(y)
                features.append(h)
        if not steering:
            return np.zeros(0), torch.zeros(0, 0)
        return torch.cat(steering).double().numpy(), torch.cat(features)

    @classmethod
    def estimated_flops(cls, config: Any, root: Path | None) -> int:
        """:meth:`flops_per_frame` from the file's tensor shapes (its header; nothing loaded)."""
        from workbench.models.checkpoints import tensor_shapes
        from workbench.models.fitted_heads import HEAD_PREFIX
        from workbench.scoring.cost import dave2_flops

        shapes = tensor_shapes(cls.checkpoint(config, root))
        head = {k[len(HEAD_PREFIX) :]: v for k, v in shapes.items() if k.startswith(HEAD_PREFIX)}
        return dave2_flops() + cls.head_flops_of(head)

    def flops_per_frame(self) -> int:
        """One DAVE-2 pass plus the scorer's own arithmetic on the features."""
        from workbench.scoring.cost import dave2_flops

        return dave2_flops() + self.head_flops_of({k: v.shape for k, v in self.head.items()})

    @classmethod
    def head_flops_of(cls, shapes: Mapping[str, Sequence[int]]) -> int:
        """The scorer's own FLOPs per frame, from the shapes of its head tensors."""
        raise NotImplementedError

    def model_bytes(self) -> int:
        """fp32 bytes of the driving model plus the stored head tensors."""
        driver = sum(p.numel() * p.element_size() for p in self.driver.parameters())
        return driver + sum(t.numel() * t.element_size() for t in self.head.values())


@dataclass(frozen=True)
class Dave2ForwardConfig:
    """The benchmark's unit of cost (the ``dave2`` row of ``bench scorers``): one DAVE-2
    forward pass, preprocessing included, in chunks of ``max_rows`` frames."""

    max_rows: int = 64


class Dave2Forward:
    """One DAVE-2 forward pass and nothing else: what the single-pass scorers' cost targets are
    stated in. Not a registered scorer (its score says nothing of misbehaviour: it is 0); the
    benchmark builds it itself."""

    name = "dave2"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: Dave2ForwardConfig, model: nn.Module) -> None:
        self.config = config
        self.model = frozen_channels_last(model)

    @classmethod
    def with_random_weights(cls, config: Dave2ForwardConfig) -> Dave2Forward:
        from workbench.models.dave2 import Dave2

        return cls(config, Dave2())

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Score 0 for every frame; ``mean`` is the predicted steering."""
        from workbench.models.preprocessing import preprocess_batch

        frames = check_frames(frames)
        steering = np.empty(len(frames), dtype=np.float64)
        with torch.inference_mode():
            x = preprocess_batch(frames)
            for start in range(0, len(frames), self.config.max_rows):
                chunk = x[start : start + self.config.max_rows]
                y = self.model(chunk.contiguous(memory_format=torch.channels_last))
                steering[start : start + len(chunk)] = y[:, 0].double().numpy()
        return {MAIN_OUTPUT: FrameScores(score=np.zeros(len(frames)), mean=steering)}

    def flops_per_frame(self) -> int:
        from workbench.scoring.cost import dave2_flops

        return dave2_flops()

    def model_bytes(self) -> int:
        return sum(p.numel() * p.element_size() for p in self.model.parameters())
