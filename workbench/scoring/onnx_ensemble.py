"""Deep Ensembles of ONNX members: ``deep_ensemble:model=DIR`` where ``DIR`` holds ``.onnx``
models with their sidecars (members of any framework, not only the project's DAVE-2s).

The score is the same as the torch ensemble's: the variance across members of the predicted
steering (:func:`~workbench.scoring.base.sample_statistics`, ``ddof`` as configured). Each
member prepares its own input as its sidecar says, so members of different input sizes can
form one ensemble.

:class:`OnnxRuntimeNetwork` is the other use of onnxruntime here: ``deep_ensemble:engine=
onnxruntime`` on ``member_*.safetensors`` checkpoints, the torch members exported in memory.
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


class OnnxRuntimeNetwork:
    """A torch network exported to ONNX in memory and run by onnxruntime: the
    ``engine=onnxruntime`` of the torch ensemble, whose members' loop
    (:class:`~workbench.scoring.deep_ensemble.MemberLoop`) is exported as one graph.

    Nothing is written to disk: the export takes 0.5 s for ten members and 3.2 s for fifty
    here (``bench/bench_engine_start.py``), and a cache would have to follow every change of
    a checkpoint. The session is made on first use and
    again whenever torch's thread count changed, so that it runs with the threads in force
    where the scorer runs (as :class:`~workbench.models.onnx_models.OnnxSteeringModel`).
    """

    def __init__(self, network: Any) -> None:
        from workbench.models.onnx_export import onnx_graph

        self.graph = onnx_graph(network)
        self._session: Any = None
        self._threads = 0

    def _ready(self) -> Any:
        import onnxruntime as ort
        import torch

        from workbench.models.onnx_models import session_options

        if self._session is None or self._threads != torch.get_num_threads():
            self._session = ort.InferenceSession(
                self.graph, sess_options=session_options(), providers=["CPUExecutionProvider"]
            )
            self._threads = torch.get_num_threads()
        return self._session

    def __call__(self, x: Any) -> np.ndarray:
        """A float32 NCHW input tensor -> the network's output as a float32 array."""
        (y,) = self._ready().run(None, {"input": np.ascontiguousarray(x.numpy())})
        return y
