"""Checkpoint format: ``NAME.safetensors`` (the state dict) beside ``NAME.json`` (the model card).

The card is a small JSON object: ``architecture`` (``dave2`` or ``selforacle``), ``config`` (the
architecture's dataclass fields), ``preprocessing``, and whatever training wrote (training data
hashes, validation loss, seed, mutant). An ensemble is a folder of member checkpoints
(``member_00.safetensors``, ``member_01.safetensors``, ... each with its card) plus
``ensemble.json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torch import nn

from workbench.errors import ModelError, no_such
from workbench.io.atomic import atomic_path, sha256_file

CARD_SUFFIX = ".json"
WEIGHTS_SUFFIX = ".safetensors"


def card_path(weights: str | Path) -> Path:
    return Path(weights).with_suffix(CARD_SUFFIX)


def save_checkpoint(model: nn.Module, path: str | Path, card: dict[str, Any]) -> Path:
    """Write weights and card atomically; returns the weights path."""
    from safetensors.torch import save_file

    path = Path(path).with_suffix(WEIGHTS_SUFFIX)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(state, str(tmp), metadata={"architecture": str(card.get("architecture", ""))})
    with atomic_path(card_path(path)) as tmp:
        tmp.write_text(json.dumps(card, indent=2, sort_keys=True, default=str) + "\n")
    return path


def read_card(path: str | Path) -> dict[str, Any]:
    """The model card beside a weights file."""
    card_file = card_path(path)
    try:
        return json.loads(card_file.read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: no model card {card_file.name} beside the weights") from None
    except ValueError as error:
        raise ModelError(f"{card_file}: model card is not valid JSON ({error})") from None


def build_model(card: dict[str, Any], where: str) -> nn.Module:
    """An untrained module of the card's architecture."""
    architecture = card.get("architecture")
    config = card.get("config", {})
    if architecture == "dave2":
        from workbench.models.dave2 import Dave2, Dave2Config

        return Dave2(Dave2Config(**config))
    if architecture == "selforacle":
        from workbench.models import selforacle

        return selforacle.SelfOracleVAE(selforacle.SelfOracleConfig(**config))
    raise ModelError(
        f"{where}: unknown architecture '{architecture}' in the model card "
        "(expected dave2 or selforacle)"
    )


def load_checkpoint(
    path: str | Path, expect: str | None = None
) -> tuple[nn.Module, dict[str, Any]]:
    """Load ``(model, card)``; ``expect`` checks the architecture (``dave2``, ``selforacle``).

    A state dict that does not fit the card's architecture is a :class:`ModelError` naming the
    mismatched tensors.
    """
    from safetensors.torch import load_file

    path = Path(path)
    if path.suffix != WEIGHTS_SUFFIX:
        path = path.with_suffix(WEIGHTS_SUFFIX)
    if not path.exists():
        raise ModelError(no_such(path, "checkpoint"))
    card = read_card(path)
    if expect is not None and card.get("architecture") != expect:
        raise ModelError(
            f"{path}: expected a {expect} checkpoint, the card says '{card.get('architecture')}'"
        )
    model = build_model(card, str(path))
    try:
        state = load_file(str(path))
    except Exception as error:
        raise ModelError(f"{path}: unreadable safetensors file ({error})") from None
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[0:3]
        raise ModelError(
            f"{path}: weights do not fit the {card.get('architecture')} architecture: "
            f"{' '.join(first)}"
        ) from None
    model.eval()
    return model, card


def tensor_shapes(path: str | Path) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every tensor of a safetensors file, read from its header (no weights
    are loaded: what a cost estimate needs of a model that is not built)."""
    from safetensors import safe_open

    path = Path(path).with_suffix(WEIGHTS_SUFFIX)
    try:
        with safe_open(str(path), framework="numpy") as tensors:
            return {name: tuple(tensors.get_slice(name).get_shape()) for name in tensors.keys()}  # noqa: SIM118
    except Exception as error:
        raise ModelError(f"{path}: unreadable safetensors file ({error})") from None


def checkpoint_sha256(path: str | Path) -> str:
    """sha256 of the weights file (what logs record as the driving model hash)."""
    return sha256_file(Path(path).with_suffix(WEIGHTS_SUFFIX))


def ensemble_members(path: str | Path) -> list[Path]:
    """Member weight files of an ensemble folder (sorted), or the file itself."""
    path = Path(path)
    if path.is_dir():
        members = sorted(path.glob(f"member_*{WEIGHTS_SUFFIX}"))
        if not members:
            raise ModelError(f"{path}: ensemble folder without member_*.safetensors files")
        return members
    return [path.with_suffix(WEIGHTS_SUFFIX)]
