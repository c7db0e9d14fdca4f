"""Files of the single-pass predictors: a driving model with what was fitted on its features.

One ``NAME.safetensors`` beside its ``NAME.json`` card (the checkpoint format of
:mod:`workbench.models.checkpoints`): the DAVE-2 weights under ``driver.*`` and the fitted
tensors under ``head.*`` (the Laplace covariance, the nominal reference features). The card says
which predictor it is (``architecture``: ``laplace`` or ``feature_knn``), the driving model it
was fitted on (name, sha256, architecture config) and how it was fitted. Copying the driving
weights (1.5 MB) makes the file self-contained: the scorer needs nothing else, and a retrained
driving model cannot silently be paired with features of another one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from workbench.errors import ModelError
from workbench.io.atomic import atomic_path
from workbench.models.checkpoints import WEIGHTS_SUFFIX, build_model, card_path, read_card

DRIVER_PREFIX = "driver."
HEAD_PREFIX = "head."


def save_fitted_head(
    path: str | Path, driver: nn.Module, head: dict[str, np.ndarray], card: dict[str, Any]
) -> Path:
    """Write the driving model's weights, the ``head`` tensors and ``card`` atomically."""
    from safetensors.torch import save_file

    path = Path(path).with_suffix(WEIGHTS_SUFFIX)
    state = {
        DRIVER_PREFIX + k: v.detach().contiguous().cpu() for k, v in driver.state_dict().items()
    }
    state.update(
        {HEAD_PREFIX + k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in head.items()}
    )
    with atomic_path(path) as tmp:
        save_file(state, str(tmp), metadata={"architecture": str(card["architecture"])})
    with atomic_path(card_path(path)) as tmp:
        tmp.write_text(json.dumps(card, indent=2, sort_keys=True, default=str) + "\n")
    return path


def load_fitted_head(
    path: str | Path, expect: str, tensors: tuple[str, ...]
) -> tuple[nn.Module, dict[str, torch.Tensor], dict[str, Any]]:
    """``(driving model, head tensors, card)`` of a file written by :func:`save_fitted_head`.

    ``expect`` is the architecture the card must name; ``tensors`` the head tensors it must
    hold (a missing one is a :class:`ModelError` naming it)."""
    from safetensors.torch import load_file

    path = Path(path).with_suffix(WEIGHTS_SUFFIX)
    if not path.exists():
        raise ModelError(f"{path}: no such file")
    card = read_card(path)
    if card.get("architecture") != expect:
        raise ModelError(
            f"{path}: expected a {expect} file, the card says '{card.get('architecture')}'"
        )
    try:
        state = load_file(str(path))
    except Exception as error:  # noqa: BLE001 - safetensors raises several types
        raise ModelError(f"{path}: unreadable safetensors file ({error})") from None
    head = {k[len(HEAD_PREFIX) :]: v for k, v in state.items() if k.startswith(HEAD_PREFIX)}
    missing = [name for name in tensors if name not in head]
    if missing:
        raise ModelError(f"{path}: no {', '.join(missing)} tensor(s) in the {expect} file")
    driver_card = {"architecture": "dave2", "config": card.get("driver", {}).get("config", {})}
    driver = build_model(driver_card, str(path))
    weights = {k[len(DRIVER_PREFIX) :]: v for k, v in state.items() if k.startswith(DRIVER_PREFIX)}
    try:
        driver.load_state_dict(weights, strict=True)
    except RuntimeError as error:
        raise ModelError(
            f"{path}: the driving model's weights do not fit DAVE-2: {str(error).splitlines()[0]}"
        ) from None
    return driver.eval(), head, card
