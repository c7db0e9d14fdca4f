"""DeepCrime-like mutation operators for DAVE-2: ``OP:PARAM`` turns a training setup into a
mutant's.

A mutant is the nominal model trained with one fault injected, so that it still drives but
fails sometimes (the paper's "mutant" benchmark). Each operator changes the architecture
(:class:`~workbench.models.dave2.Dave2Config`) or the training (:class:`TrainConfig`):

============================== ========================================================
``change_activation:NAME``     activation of every hidden layer (elu, tanh, sigmoid, linear)
``change_dropout:RATE``        dropout rate after every hidden layer (0 < RATE < 1)
``change_label:FRACTION``      that fraction of training labels swapped among themselves
``change_loss:mae``            mean absolute error instead of MSE
``add_regularisation:KIND``    weight regulariser ``l1``, ``l2`` or ``l1_l2`` (Keras default
                               strength 0.01), or ``KIND=STRENGTH`` (``l2=0.001``)
``reduce_training:FRACTION``   train on that fraction of the training split
``change_epochs:N``            exactly N epochs, early stopping off (the best-validation
                               weights of those N are kept, as for every model)
============================== ========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from workbench.errors import ConfigError
from workbench.models.dave2 import ACTIVATIONS, Dave2Config
from workbench.models.training import LOSSES, TrainConfig

DEFAULT_REGULARISATION = 0.01  # Keras' default strength for l1()/l2()/l1_l2()


def _fraction(param: str, operator: str, low_open: bool = True) -> float:
    try:
        value = float(param)
    except ValueError:
        raise ConfigError(f"mutant {operator}: expected a number, got '{param}'") from None
    if not (0.0 < value < 1.0 if low_open else 0.0 <= value < 1.0):
        raise ConfigError(
            f"mutant {operator}: expected a value strictly between 0 and 1, got {value}"
        )
    return value


def _activation(
    model: Dave2Config, train: TrainConfig, param: str
) -> tuple[Dave2Config, TrainConfig]:
    if param not in ACTIVATIONS:
        raise ConfigError(
            f"mutant change_activation: unknown activation '{param}'. "
            f"Available: {', '.join(ACTIVATIONS)}"
        )
    if param == model.activation:
        raise ConfigError(f"mutant change_activation: the model already uses '{param}'")
    return replace(model, activation=param), train


def _dropout(model: Dave2Config, train: TrainConfig, param: str) -> tuple[Dave2Config, TrainConfig]:
    rate = _fraction(param, "change_dropout")
    if rate == model.dropout_rate:
        raise ConfigError(f"mutant change_dropout: the model already has dropout rate {rate}")
    return replace(model, dropout_rate=rate), train


def _label(model: Dave2Config, train: TrainConfig, param: str) -> tuple[Dave2Config, TrainConfig]:
    return model, replace(train, label_noise=_fraction(param, "change_label"))


def _loss(model: Dave2Config, train: TrainConfig, param: str) -> tuple[Dave2Config, TrainConfig]:
    if param not in LOSSES:
        raise ConfigError(
            f"mutant change_loss: unknown loss '{param}'. Available: {', '.join(LOSSES)}"
        )
    if param == train.loss:
        raise ConfigError(f"mutant change_loss: training already uses '{param}'")
    return model, replace(train, loss=param)


def _regularisation(
    model: Dave2Config, train: TrainConfig, param: str
) -> tuple[Dave2Config, TrainConfig]:
    kind, _, strength_text = param.partition("=")
    if kind not in ("l1", "l2", "l1_l2"):
        raise ConfigError(
            "mutant add_regularisation: expected l1, l2 or l1_l2 (optionally =STRENGTH), "
            f"got '{param}'"
        )
    try:
        strength = float(strength_text) if strength_text else DEFAULT_REGULARISATION
    except ValueError:
        raise ConfigError(
            f"mutant add_regularisation: strength '{strength_text}' is not a number"
        ) from None
    if strength <= 0:
        raise ConfigError(f"mutant add_regularisation: strength must be positive, got {strength}")
    l1 = strength if kind in ("l1", "l1_l2") else train.l1
    l2 = strength if kind in ("l2", "l1_l2") else train.l2
    return model, replace(train, l1=l1, l2=l2)


def _reduce(model: Dave2Config, train: TrainConfig, param: str) -> tuple[Dave2Config, TrainConfig]:
    return model, replace(train, data_fraction=_fraction(param, "reduce_training"))


def _epochs(model: Dave2Config, train: TrainConfig, param: str) -> tuple[Dave2Config, TrainConfig]:
    try:
        epochs = int(param)
    except ValueError:
        raise ConfigError(
            f"mutant change_epochs: expected a whole number of epochs, got '{param}'"
        ) from None
    if epochs < 1:
        raise ConfigError(f"mutant change_epochs: expected at least 1 epoch, got {epochs}")
    if epochs == train.epochs and not train.early_stopping:
        raise ConfigError(f"mutant change_epochs: training already runs exactly {epochs} epochs")
    return model, replace(train, epochs=epochs, early_stopping=False)


OPERATORS = {
    "change_activation": _activation,
    "change_dropout": _dropout,
    "change_label": _label,
    "change_loss": _loss,
    "add_regularisation": _regularisation,
    "reduce_training": _reduce,
    "change_epochs": _epochs,
}
EXAMPLES = {
    "change_activation": "elu",
    "change_dropout": "0.3",
    "change_label": "0.3",
    "change_loss": "mae",
    "add_regularisation": "l2",
    "reduce_training": "0.3",
    "change_epochs": "1",
}


@dataclass(frozen=True)
class Mutant:
    """One mutation: operator and parameter, as written ``OP:PARAM``."""

    operator: str
    param: str

    def __post_init__(self) -> None:
        if self.operator not in OPERATORS:
            raise ConfigError(
                f"unknown mutation operator '{self.operator}'. Available: {', '.join(OPERATORS)}"
            )

    @classmethod
    def parse(cls, text: str) -> Mutant:
        """``"change_loss:mae"`` -> ``Mutant("change_loss", "mae")``."""
        operator, sep, param = text.partition(":")
        if not sep or not param:
            raise ConfigError(
                f"mutant '{text}': expected OP:PARAM, e.g. change_activation:elu. "
                f"Operators: {', '.join(OPERATORS)}"
            )
        return cls(operator.strip(), param.strip())

    @property
    def name(self) -> str:
        """A file-name friendly label, e.g. ``change_loss-mae``."""
        return f"{self.operator}-{self.param}".replace("=", "-").replace(":", "-")

    def __str__(self) -> str:
        return f"{self.operator}:{self.param}"

    def apply(self, model: Dave2Config, train: TrainConfig) -> tuple[Dave2Config, TrainConfig]:
        """The mutant's architecture and training configuration (validated)."""
        return OPERATORS[self.operator](model, train, self.param)
