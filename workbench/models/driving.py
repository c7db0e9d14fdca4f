"""Trained DAVE-2 checkpoints as closed-loop drivers for ``workbench simulate --driver MODEL``.

:func:`load_driver` accepts

- one checkpoint (``model.safetensors`` with its card): the network's prediction;
- an ensemble folder (``member_*.safetensors``): the mean of the members' predictions;
- an ONNX model ``NAME.onnx`` with its JSON sidecar, or a folder of them
  (:mod:`workbench.models.onnx_models`): the mean of their predictions;
- an MC-Dropout checkpoint (card ``config.dropout_rate > 0``): by default dropout is off at
  driving time (weight-scaling inference, the usual deterministic approximation of the MC mean,
  one forward pass per frame); ``mc_samples=S`` drives with the mean of S stochastic passes
  instead (S times slower; what the upstream online scorer does).

The steering is clipped to [-1, 1]. ``sha256`` is the checkpoint's sha256 (for an ensemble,
the sha256 of its members' hashes in member order), what the log records as
``driving_model_sha256``. The driver satisfies the simulator's ``Driver`` protocol
(``name``, ``sha256``, ``reset(seed)``, ``act(obs) -> steering``) by duck typing, so this module
does not import the simulator.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from workbench.errors import ModelError, no_such
from workbench.models.checkpoints import checkpoint_sha256, ensemble_members, load_checkpoint
from workbench.models.dave2 import Dave2
from workbench.models.onnx_models import OnnxDriver, is_onnx, onnx_sha256
from workbench.models.preprocessing import preprocess_batch


class Dave2Driver:
    """Drives with the mean steering of one or more DAVE-2 networks.

    Args:
        models: the networks (one, or an ensemble's members).
        name: what the log calls the driving model.
        sha256: the checkpoint hash recorded in the log.
        mc_samples: 0 = deterministic (dropout off); S > 0 = mean of S passes with dropout on.
    """

    def __init__(self, models: list[Dave2], name: str, sha256: str, mc_samples: int = 0) -> None:
        if not models:
            raise ModelError(f"driver {name}: no networks")
        if mc_samples < 0:
            raise ModelError(f"driver {name}: mc_samples must be >= 0, got {mc_samples}")
        if mc_samples and not all(m.has_dropout for m in models):
            raise ModelError(
                f"driver {name}: mc_samples={mc_samples} needs a model with dropout "
                "(card dropout_rate > 0)"
            )
        self.models = models
        self.name = name
        self.sha256 = sha256
        self.mc_samples = mc_samples
        self._generator_seed = 0
        for model in models:
            model.eval()

    def reset(self, seed: int | None = None) -> None:
        """Start a run: seeds the dropout masks of MC sampling (no effect otherwise)."""
        self._generator_seed = 0 if seed is None else int(seed)
        if self.mc_samples:
            torch.manual_seed(self._generator_seed)

    @torch.inference_mode()
    def predict(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` RGB uint8 -> ``(B,)`` steering in [-1, 1].

        The mean over networks/samples.
        """
        x = preprocess_batch(frames)
        outputs = []
        for model in self.models:
            if self.mc_samples:
                model.train()  # dropout on; DAVE-2 has no batch norm, so nothing else changes
                repeated = x.repeat_interleave(self.mc_samples, dim=0)
                y = model(repeated).view(len(x), self.mc_samples).mean(dim=1)
                model.eval()
            else:
                y = model(x).view(len(x))
            outputs.append(y)
        steering = torch.stack(outputs).mean(dim=0).numpy()
        return np.clip(steering, -1.0, 1.0)

    def act(self, obs: Any) -> float:
        """Steering for one observation (``obs.image``: ``(160, 320, 3)`` RGB uint8)."""
        image = np.asarray(obs.image)
        return float(self.predict(image[None])[0])

    def __repr__(self) -> str:
        return (
            f"Dave2Driver({self.name!r}, networks={len(self.models)}, mc_samples={self.mc_samples})"
        )


def driver_sha256(path: Path) -> str:
    """The recorded hash: the checkpoint's sha256, or for an ensemble folder the sha256 of the
    members' hashes joined by newlines in member order (ONNX models: :func:`onnx_sha256`)."""
    if is_onnx(path):
        return onnx_sha256(path)
    members = ensemble_members(path)
    if path.is_dir():
        joined = "\n".join(checkpoint_sha256(m) for m in members)
        return hashlib.sha256(joined.encode()).hexdigest()
    return checkpoint_sha256(members[0])


def load_driver(path: str | Path, *, mc_samples: int = 0) -> Dave2Driver | OnnxDriver:
    """A driver from a DAVE-2 checkpoint or ensemble folder (see the module docstring), or
    from an ONNX model or folder of them (:class:`~workbench.models.onnx_models.OnnxDriver`)."""
    path = Path(path)
    if is_onnx(path):
        if mc_samples:
            raise ModelError(f"{path}: an ONNX model drives deterministically (no mc_samples)")
        return OnnxDriver(path)
    if not path.exists() and not path.with_suffix(".safetensors").exists():
        raise ModelError(
            f"{no_such(path, 'model')} (expected a .safetensors checkpoint or an ensemble folder)"
        )
    models: list[Dave2] = []
    for member in ensemble_members(path):
        model, _card = load_checkpoint(member, expect="dave2")
        assert isinstance(model, Dave2)
        models.append(model)
    name = path.name if path.is_dir() else path.with_suffix("").name
    return Dave2Driver(models, name=name, sha256=driver_sha256(path), mc_samples=mc_samples)
