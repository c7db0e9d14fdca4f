"""A scorer module of the shape the registry expects, for the tests of "adding a scorer".

It is not registered; a test registers it with one :class:`~workbench.scoring.ScorerEntry`
(``monkeypatch.setitem(REGISTRY, ...)``) and checks that the benchmark, the CLI help and the
shared scorer tests pick it up with no other edit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.errors import ConfigError
from workbench.scoring.base import MAIN_OUTPUT, BenchCase, FrameScores, check_frames


@dataclass(frozen=True)
class BrightnessConfig:
    """Score = ``scale`` x the mean brightness of the frame in [0, 1]."""

    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.scale < 0:
            raise ConfigError(f"brightness: scale must be >= 0, got {self.scale}")

    def default_label(self) -> str:
        return "brightness"


class BrightnessScorer:
    """No model: the mean brightness of each frame (higher = brighter)."""

    name = "brightness"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: BrightnessConfig) -> None:
        self.config = config

    @classmethod
    def from_files(cls, config: BrightnessConfig, _root: Path) -> BrightnessScorer:
        return cls(config)

    @staticmethod
    def model_paths(_config: BrightnessConfig, _root: Path) -> list[Path]:
        return []

    @classmethod
    def with_random_weights(cls, config: BrightnessConfig) -> BrightnessScorer:
        return cls(config)

    def reset(self) -> None:
        """Stateless."""

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        frames = check_frames(frames)
        brightness = frames.reshape(len(frames), -1).mean(axis=1, dtype=np.float64) / 255.0
        return {MAIN_OUTPUT: FrameScores(score=self.config.scale * brightness)}

    def flops_per_frame(self) -> int:
        return 160 * 320 * 3  # one addition per value

    def model_bytes(self) -> int:
        return 0


CONFIG = BrightnessConfig
SCORER = BrightnessScorer
BENCH_CASES = (BenchCase("brightness", BrightnessConfig(), quick=True),)
