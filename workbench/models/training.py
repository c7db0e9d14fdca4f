"""Training DAVE-2 on arrays: the paper's recipe, with the knobs the mutants turn.

Recipe (replication package of the ICST 2024 paper): Adam with learning rate 1e-4, MSE loss,
batch 128, an 80/20 train/validation split, augmentation of 60 % of the training samples
(:mod:`workbench.models.augmentation`), L2 weight regularisation 1e-6 on the kernels, early
stopping on the validation loss (patience, minimum delta) keeping the best weights.

Input is the cropped 80x160 RGB uint8 images (:func:`~workbench.models.preprocessing.crop_resize`
of each frame) and the expert's steering; no file is opened here.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from workbench import defaults
from workbench.errors import ConfigError
from workbench.models.augmentation import AugmentConfig, augment_batch
from workbench.models.dave2 import Dave2, Dave2Config
from workbench.models.preprocessing import small_batch_to_tensor

LOSSES = ("mse", "mae")


@dataclass(frozen=True)
class TrainConfig:
    """How one DAVE-2 is trained. The defaults are the paper's recipe."""

    epochs: int = defaults.DAVE2_EPOCHS
    batch_size: int = defaults.DAVE2_BATCH_SIZE
    learning_rate: float = defaults.DAVE2_LEARNING_RATE
    loss: str = "mse"
    # Keras-style kernel regulariser: loss += l2 * sum(w ** 2) over conv/dense weights
    l2: float = 1e-6
    l1: float = 0.0  # loss += l1 * sum(|w|) (the add-weights-regularisation mutant)
    patience: int = defaults.DAVE2_PATIENCE
    min_delta: float = defaults.DAVE2_MIN_DELTA
    validation_fraction: float = 0.2
    split_seed: int = 0  # the split is fixed, so members of an ensemble see the same training data
    seed: int = 0  # initialisation, shuffling, augmentation and dropout
    label_noise: float = 0.0  # fraction of training labels swapped with others' (change_label)
    data_fraction: float = 1.0  # fraction of the training split kept (reduced training)
    early_stopping: bool = True
    max_steps_per_epoch: int | None = None  # caps an epoch (tests, quick runs)
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ConfigError(f"epochs must be at least 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size must be at least 1, got {self.batch_size}")
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate must be positive, got {self.learning_rate}")
        if self.loss not in LOSSES:
            raise ConfigError(f"unknown loss '{self.loss}'. Available: {', '.join(LOSSES)}")
        if self.l1 < 0 or self.l2 < 0:
            raise ConfigError("regularisation weights must not be negative")
        if self.patience < 1:
            raise ConfigError(f"patience must be at least 1, got {self.patience}")
        if not 0.0 < self.validation_fraction < 1.0:
            raise ConfigError(
                f"validation_fraction must be in (0, 1), got {self.validation_fraction}"
            )
        if not 0.0 <= self.label_noise <= 1.0:
            raise ConfigError(f"label_noise must be in [0, 1], got {self.label_noise}")
        if not 0.0 < self.data_fraction <= 1.0:
            raise ConfigError(f"data_fraction must be in (0, 1], got {self.data_fraction}")
        if self.max_steps_per_epoch is not None and self.max_steps_per_epoch < 1:
            raise ConfigError("max_steps_per_epoch must be at least 1")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class EpochRecord:
    """Losses after one epoch (training loss: mean over its batches, without regularisation)."""

    epoch: int
    train_loss: float
    val_loss: float
    seconds: float
    improved: bool


@dataclass
class TrainResult:
    """The trained model (best validation weights restored) and how training went."""

    model: Dave2
    history: list[EpochRecord]
    best_epoch: int
    best_val_loss: float
    n_train: int
    n_val: int
    stopped_early: bool

    def summary(self) -> dict:
        """What the model card records about training."""
        return {
            "best_epoch": self.best_epoch,
            "val_loss": self.best_val_loss,
            "epochs_run": len(self.history),
            "stopped_early": self.stopped_early,
            "n_train": self.n_train,
            "n_val": self.n_val,
            "history": [asdict(r) for r in self.history],
        }


StepCallback = Callable[[int, int, int, float], None]  # (epoch, step, steps_per_epoch, batch loss)
EpochCallback = Callable[[EpochRecord], None]


def split_indices(n: int, validation_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded random split of ``range(n)`` into (train, validation) indexes, both sorted."""
    if n < 2:
        raise ConfigError(f"need at least 2 samples to split into training and validation, got {n}")
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(n - 1, max(1, round(n * validation_fraction)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def swap_labels(steering: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """A copy where ``fraction`` of the labels are permuted among themselves (regression's
    analogue of DeepCrime's change_label: the chosen frames get another frame's steering)."""
    out = steering.copy()
    chosen = rng.choice(len(out), size=round(len(out) * fraction), replace=False)
    out[chosen] = out[rng.permutation(chosen)]
    return out


def regularisation(model: nn.Module, l1: float, l2: float) -> torch.Tensor:
    """``l1 * sum|w| + l2 * sum w^2`` over the conv and dense kernels (not the biases, as
    Keras)."""
    total = torch.zeros(())
    if not (l1 or l2):
        return total
    for module in model.modules():
        if isinstance(module, (nn.Conv2d, nn.Linear)):
            if l2:
                total = total + l2 * module.weight.pow(2).sum()
            if l1:
                total = total + l1 * module.weight.abs().sum()
    return total


def _loss_fn(name: str) -> nn.Module:
    return nn.MSELoss() if name == "mse" else nn.L1Loss()


@torch.inference_mode()
def evaluate_loss(
    model: nn.Module, inputs: torch.Tensor, targets: torch.Tensor, loss: str, batch_size: int = 256
) -> float:
    """Mean loss of ``model`` (in eval mode) over ``(N, 3, 80, 160)`` inputs, ``(N,)`` targets."""
    was_training = model.training
    model.eval()
    fn = _loss_fn(loss)
    total = 0.0
    for start in range(0, len(inputs), batch_size):
        x = inputs[start : start + batch_size]
        y = targets[start : start + batch_size]
        total += float(fn(model(x).squeeze(1), y)) * len(x)
    model.train(was_training)
    return total / len(inputs)


def train_dave2(
    images: np.ndarray,
    steering: np.ndarray,
    config: TrainConfig,
    model_config: Dave2Config | None = None,
    *,
    on_step: StepCallback | None = None,
    on_epoch: EpochCallback | None = None,
) -> TrainResult:
    """Train one DAVE-2 on ``(N, 80, 160, 3)`` RGB uint8 crops and ``(N,)`` steering in [-1, 1].

    Mutants are expressed in ``config`` (loss, regularisation, label noise, data fraction,
    epochs) and ``model_config`` (activation, dropout rate). Returns the model with its best
    validation weights, in eval mode.
    """
    steering = _checked_training_data(images, steering)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    train_idx, val_idx, train_labels = _training_split(steering, config)
    val_inputs = small_batch_to_tensor(images[val_idx])
    val_targets = torch.from_numpy(steering[val_idx])

    model = Dave2(model_config or Dave2Config())
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    steps = math.ceil(len(train_idx) / config.batch_size)
    if config.max_steps_per_epoch is not None:
        steps = min(steps, config.max_steps_per_epoch)
    epoch_data = _EpochData(images, train_idx, train_labels, steps)

    history: list[EpochRecord] = []
    best = _BestWeights(model)
    stopped_early = False
    for epoch in range(1, config.epochs + 1):
        started = time.perf_counter()
        train_loss = _train_epoch(model, optimiser, epoch_data, rng, config, epoch, on_step)
        val_loss = evaluate_loss(model, val_inputs, val_targets, config.loss)
        improved = best.update(model, epoch, val_loss, config.min_delta)
        record = EpochRecord(epoch, train_loss, val_loss, time.perf_counter() - started, improved)
        history.append(record)
        if on_epoch is not None:
            on_epoch(record)
        if config.early_stopping and best.since_best >= config.patience:
            stopped_early = True
            break
    model.load_state_dict(best.state)
    model.eval()
    return TrainResult(
        model, history, best.epoch, best.val_loss, len(train_idx), len(val_idx), stopped_early
    )


def _checked_training_data(images: np.ndarray, steering: np.ndarray) -> np.ndarray:
    """The steering labels as float32, after checking both arrays."""
    if images.ndim != 4 or images.shape[1:] != (80, 160, 3) or images.dtype != np.uint8:
        raise ConfigError(
            f"expected (N, 80, 160, 3) uint8 crops, got {images.shape} {images.dtype}"
        )
    steering = np.asarray(steering, dtype=np.float32)
    if steering.shape != (len(images),):
        raise ConfigError(f"expected {len(images)} steering labels, got shape {steering.shape}")
    if not np.all(np.isfinite(steering)):
        raise ConfigError("steering labels contain NaN or infinite values")
    return steering


def _training_split(
    steering: np.ndarray, config: TrainConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(train indexes, validation indexes, training labels)``: the fixed split, reduced and
    with swapped labels as the mutants ask (each from its own generator off ``split_seed``)."""
    train_idx, val_idx = split_indices(len(steering), config.validation_fraction, config.split_seed)
    if config.data_fraction < 1.0:
        keep = max(1, round(len(train_idx) * config.data_fraction))
        chosen = np.random.default_rng(config.split_seed + 1).choice(train_idx, keep, replace=False)
        train_idx = np.sort(chosen)
    train_labels = steering[train_idx]
    if config.label_noise > 0:
        noise_rng = np.random.default_rng(config.split_seed + 2)
        train_labels = swap_labels(train_labels, config.label_noise, noise_rng)
    return train_idx, val_idx, train_labels


@dataclass(frozen=True)
class _EpochData:
    """The training split an epoch draws its batches from."""

    images: np.ndarray  # (N, 80, 160, 3) every crop
    train_idx: np.ndarray  # indexes of the training split
    labels: np.ndarray  # the (possibly swapped) labels of train_idx
    steps: int  # batches per epoch


class _BestWeights:
    """Early stopping's memory: the best validation loss, its epoch and weights."""

    def __init__(self, model: nn.Module) -> None:
        self.val_loss = math.inf
        self.epoch = 0
        self.state = copy.deepcopy(model.state_dict())
        self.since_best = 0

    def update(self, model: nn.Module, epoch: int, val_loss: float, min_delta: float) -> bool:
        """Record an epoch; True when it improved on the best by more than ``min_delta``."""
        if val_loss < self.val_loss - min_delta:
            self.val_loss, self.epoch, self.since_best = val_loss, epoch, 0
            self.state = copy.deepcopy(model.state_dict())
            return True
        self.since_best += 1
        return False


def _train_epoch(
    model: nn.Module,
    optimiser: torch.optim.Optimizer,
    data: _EpochData,
    rng: np.random.Generator,
    config: TrainConfig,
    epoch: int,
    on_step: StepCallback | None,
) -> float:
    """One pass over shuffled, augmented batches; the mean data loss (without regularisation)."""
    model.train()
    loss_fn = _loss_fn(config.loss)
    order = rng.permutation(len(data.train_idx))
    running = 0.0
    for step in range(data.steps):
        batch = order[step * config.batch_size : (step + 1) * config.batch_size]
        crops, labels = augment_batch(
            data.images[data.train_idx[batch]], data.labels[batch], rng, config.augment
        )
        prediction = model(small_batch_to_tensor(crops)).squeeze(1)
        data_loss = loss_fn(prediction, torch.from_numpy(labels))
        loss = data_loss + regularisation(model, config.l1, config.l2)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        running += float(data_loss.detach())
        if on_step is not None:
            on_step(epoch, step + 1, data.steps, float(data_loss.detach()))
    return running / data.steps
