"""One DAVE-2 forward pass that also returns the activations of a hidden dense layer.

The single-pass scorers (``laplace``, ``feature_knn``, ``feature_mahalanobis``) and their
fitting (``workbench train laplace|feature-knn``) read the network's own features from the same
pass that predicts the steering, so a score costs one forward pass.
"""

from __future__ import annotations

import torch
from torch import nn

from workbench.errors import ConfigError

# the dense layers whose (activated) outputs can be read as features; ``fc3``'s output is the
# penultimate layer, the input of the last linear layer ``fc4``
FEATURE_LAYERS = {"fc1": 100, "fc2": 50, "fc3": 10}
PENULTIMATE = "fc3"


def check_layer(layer: str, where: str) -> str:
    """``layer`` if it names a feature layer, else a :class:`ConfigError` listing them."""
    if layer not in FEATURE_LAYERS:
        raise ConfigError(
            f"{where}: unknown feature layer '{layer}' (layers: {', '.join(FEATURE_LAYERS)})"
        )
    return layer


def forward_with_features(
    model: nn.Module, x: torch.Tensor, layer: str = PENULTIMATE
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, 3, 80, 160)`` -> (``(B,)`` steering, ``(B, D)`` activations of ``layer``).

    The same arithmetic as ``Dave2.forward`` (dropout, if any, as the module's mode says).
    """
    from workbench.models.dave2 import CONV_LAYERS, DENSE_LAYERS

    check_layer(layer, "features")
    h = x
    for name in CONV_LAYERS:
        h = model.dropout(model.act(getattr(model, name)(h)))
    h = torch.flatten(h, 1)
    features = h
    for name in DENSE_LAYERS[:-1]:
        h = model.dropout(model.act(getattr(model, name)(h)))
        if name == layer:
            features = h
    return model.fc4(h)[:, 0], features
