"""Deep Ensembles of ONNX members: ``deep_ensemble:model=DIR`` where ``DIR`` holds ``.onnx``
models with their sidecars (members of any framework, not only the project's DAVE-2s).

The score is the same as the torch ensemble's: the variance across members of the predicted
steering (:func:`~workbench.scoring.base.sample_statistics`, ``ddof`` as configured). Each
member prepares its own input as its sidecar says, so members of different input sizes can
form one ensemble.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from workbench.errors import ConfigError, ModelError
from workbench.scoring.base import MAIN_OUTPUT, FrameScores, check_frames, sample_statistics


class OnnxDeepEnsembleScorer:
    """Variance across the predictions of ONNX members (see the module docstring).

    Args:
        config: a :class:`~workbench.scoring.deep_ensemble.DeepEnsembleConfig`.
        members: :class:`~workbench.models.onnx_models.OnnxSteeringModel` s, at least 2.
    """

    name = "deep_ensemble"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: Any, members: list[Any]) -> None:
        if len(members) < 2:
            raise ModelError(f"deep_ensemble needs at least 2 members, got {len(members)}")
        if len(members) - config.ddof < 1:
            raise ConfigError(
                f"deep_ensemble: ddof={config.ddof} needs more than {config.ddof} members"
            )
        self.config = config
        self.members = members

    @property
    def n_members(self) -> int:
        return len(self.members)

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def predictions(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` uint8 -> ``(B, N)`` member predictions."""
        frames = check_frames(frames)
        per_chunk = max(1, self.config.max_rows // self.n_members)
        out = np.empty((len(frames), self.n_members), dtype=np.float64)
        for start in range(0, len(frames), per_chunk):
            chunk = frames[start : start + per_chunk]
            for j, member in enumerate(self.members):
                out[start : start + len(chunk), j] = member.predict(chunk)
        return out

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: variance across members (score), mean, std; n_samples = N."""
        return {MAIN_OUTPUT: sample_statistics(self.predictions(frames), ddof=self.config.ddof)}

    def model_bytes(self) -> int:
        """Bytes of the member files."""
        return sum(member.file_bytes() for member in self.members)
