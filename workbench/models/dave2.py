"""DAVE-2 (Bojarski et al. 2016) as in the ICST 2024 replication package, in torch.

Input ``(B, 3, 80, 160)`` float32 (see :mod:`workbench.models.preprocessing`); output
``(B, 1)`` steering in [-1, 1] (unbounded regression output, clipped by the driver).
conv 24@5x5/2, 36@5x5/2, 48@5x5/2, 64@3x3, 64@3x3; dense 100, 50, 10, 1; 386,619 parameters.
The MC-Dropout variant puts dropout after every conv and dense layer (not after the output),
kept active at inference by the scorer.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from workbench.errors import ConfigError

ACTIVATIONS = {
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "tanh": nn.Tanh,
    "sigmoid": nn.Sigmoid,
    "linear": nn.Identity,
}
CONV_LAYERS = ("conv1", "conv2", "conv3", "conv4", "conv5")
DENSE_LAYERS = ("fc1", "fc2", "fc3", "fc4")


@dataclass(frozen=True)
class Dave2Config:
    """Architecture of one DAVE-2 network."""

    dropout_rate: float = 0.0  # > 0: the MC-Dropout variant (dropout after every hidden layer)
    activation: str = "relu"

    def __post_init__(self) -> None:
        if not 0.0 <= self.dropout_rate < 1.0:
            raise ConfigError(f"dropout_rate must be in [0, 1), got {self.dropout_rate}")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(
                f"unknown activation '{self.activation}'. Available: {', '.join(ACTIVATIONS)}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


class Dave2(nn.Module):
    """DAVE-2 steering regressor. Layers are named ``conv1..conv5`` and ``fc1..fc4``."""

    def __init__(self, config: Dave2Config | None = None) -> None:
        super().__init__()
        self.config = config or Dave2Config()
        self.conv1 = nn.Conv2d(3, 24, 5, stride=2)
        self.conv2 = nn.Conv2d(24, 36, 5, stride=2)
        self.conv3 = nn.Conv2d(36, 48, 5, stride=2)
        self.conv4 = nn.Conv2d(48, 64, 3)
        self.conv5 = nn.Conv2d(64, 64, 3)
        self.fc1 = nn.Linear(64 * 3 * 13, 100)
        self.fc2 = nn.Linear(100, 50)
        self.fc3 = nn.Linear(50, 10)
        self.fc4 = nn.Linear(10, 1)
        self.act = ACTIVATIONS[self.config.activation]()
        self.dropout = nn.Dropout(self.config.dropout_rate)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Keras' defaults, as the upstream model: Glorot-uniform kernels, zero biases.

        torch's default (Kaiming-uniform with a = sqrt(5)) starts the small dense head with
        narrower weights; trained briefly at lr 1e-4 the ReLUs of ``fc3`` then tend to die and
        the network predicts one constant steering for most frames."""
        for name in CONV_LAYERS + DENSE_LAYERS:
            layer = getattr(self, name)
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)

    @property
    def has_dropout(self) -> bool:
        return self.config.dropout_rate > 0

    def hidden(self, x: torch.Tensor, start: int = 0) -> torch.Tensor:
        """Run the hidden layers from index ``start`` (0 = conv1 ... 7 = fc3) with activation and
        dropout after each; returns the input of ``fc4``. Lets scorers share the layers before
        the first dropout across samples."""
        layers = [getattr(self, n) for n in CONV_LAYERS + DENSE_LAYERS[:-1]]
        for index in range(start, len(layers)):
            if index == len(CONV_LAYERS):
                x = torch.flatten(x, 1)
            x = self.dropout(self.act(layers[index](x)))
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc4(self.hidden(x))
