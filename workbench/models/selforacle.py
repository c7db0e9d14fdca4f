"""The SelfOracle VAE (Stocco et al., ICSE 2020) as in the ICST 2024 replication package.

Input: the whole camera frame (no crop) resized to 80x160 RGB, scaled to [0, 1] and flattened to
38,400 values. Encoder: dense 512 ReLU -> (z_mean, z_log_var), latent size 2. Decoder: dense 512
ReLU -> dense 38,400 sigmoid. 39.4 M parameters (157 MB in fp32). Trained on nominal frames with
upstream's loss (:func:`vae_loss`): the reconstruction error of a sampled latent plus
``kl_weight`` x the KL divergence, where ``kl_weight`` is 0 by default, as the
``track1-MSE-latent2`` VAE the replication package evaluates (``LOSS_SAO_MODEL = "MSE"``: its
``train_step`` adds no KL term). The misbehaviour score of a frame is its reconstruction MSE
(higher = less like the nominal training frames).

Difference from upstream: the upstream scorer decodes a latent *sampled* from the encoder, so
its scores are random; here the decoder gets ``z_mean``, so a frame always gets the same score.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from workbench import defaults
from workbench.errors import ConfigError
from workbench.models.preprocessing import resize_whole_frame

INPUT_HEIGHT, INPUT_WIDTH, INPUT_CHANNELS = 80, 160, 3
INPUT_SIZE = INPUT_HEIGHT * INPUT_WIDTH * INPUT_CHANNELS


@dataclass(frozen=True)
class SelfOracleConfig:
    """Architecture of the VAE."""

    hidden: int = 512
    latent: int = 2

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.latent < 1:
            raise ConfigError(
                f"hidden and latent sizes must be >= 1, got {self.hidden}, {self.latent}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


class SelfOracleVAE(nn.Module):
    """Dense VAE over flattened ``(B, 38400)`` inputs in [0, 1]."""

    def __init__(self, config: SelfOracleConfig | None = None) -> None:
        super().__init__()
        self.config = config or SelfOracleConfig()
        hidden, latent = self.config.hidden, self.config.latent
        self.enc = nn.Linear(INPUT_SIZE, hidden)
        self.z_mean = nn.Linear(hidden, latent)
        self.z_log_var = nn.Linear(hidden, latent)
        self.dec = nn.Linear(latent, hidden)
        self.out = nn.Linear(hidden, INPUT_SIZE)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 38400)`` -> ``(z_mean, z_log_var)``, each ``(B, latent)``."""
        h = torch.relu(self.enc(x))
        return self.z_mean(h), self.z_log_var(h)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """``(B, latent)`` -> ``(B, 38400)`` reconstruction in [0, 1]."""
        return torch.sigmoid(self.out(torch.relu(self.dec(z))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic reconstruction (decoder of ``z_mean``)."""
        return self.decode(self.encode(x)[0])

    def reconstruction_error(self, x: torch.Tensor) -> torch.Tensor:
        """Per-frame reconstruction MSE ``(B,)`` (higher = more anomalous)."""
        return torch.mean((self.forward(x) - x) ** 2, dim=1)


def selforacle_pixels(frames: np.ndarray) -> np.ndarray:
    """``(B, H, W, 3)`` RGB uint8 -> ``(B, 38400)`` uint8: the whole frame resized to 80x160,
    flattened."""
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(
            f"expected a (B, H, W, 3) uint8 RGB batch, got {frames.shape} {frames.dtype}"
        )
    out = np.empty((len(frames), INPUT_HEIGHT, INPUT_WIDTH, 3), dtype=np.uint8)
    for i, frame in enumerate(frames):
        out[i] = resize_whole_frame(frame)  # as upstream's utils.resize (bilinear)
    return out.reshape(len(frames), -1)


def preprocess_selforacle(frames: np.ndarray) -> torch.Tensor:
    """``(B, H, W, 3)`` RGB uint8 -> ``(B, 38400)`` float32 in [0, 1] (the VAE's input)."""
    return torch.from_numpy(selforacle_pixels(frames)).float().div_(255.0)


@dataclass(frozen=True)
class SelfOracleTraining:
    """How the VAE is trained (seeded; the defaults are short enough for the demo)."""

    epochs: int = defaults.SELFORACLE_EPOCHS
    batch_size: int = defaults.SELFORACLE_BATCH_SIZE
    learning_rate: float = defaults.SELFORACLE_LEARNING_RATE
    kl_weight: float = defaults.SELFORACLE_KL_WEIGHT  # 1.0 = upstream's "VAE" loss
    seed: int = 0

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(
                f"epochs and batch_size must be >= 1, got {self.epochs}, {self.batch_size}"
            )
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate must be > 0, got {self.learning_rate}")
        if not self.kl_weight >= 0:
            raise ConfigError(f"kl_weight must be >= 0, got {self.kl_weight}")


def vae_loss(
    model: SelfOracleVAE, x: torch.Tensor, kl_weight: float, generator: torch.Generator
) -> torch.Tensor:
    """Upstream's training loss (``selforacle/vae.py``, ``VAE.train_step``).

    The decoder gets a latent sampled with the reparameterisation trick (upstream samples in
    both its "MSE" and "VAE" modes); the reconstruction term is the batch mean of the per-frame
    MSE times 80 x 160 (as upstream, which scales by the pixels, not the 38,400 values); the KL
    term is upstream's ``-0.5 x mean(1 + log_var - mean^2 - exp(log_var))`` over batch and latent
    dimensions, weighted by ``kl_weight`` (upstream: 0 for ``track1-MSE-latent2``, 1 for "VAE").
    """
    z_mean, z_log_var = model.encode(x)
    eps = torch.randn(z_mean.shape, generator=generator)
    z = z_mean + torch.exp(0.5 * z_log_var) * eps
    reconstruction = model.decode(z)
    loss = torch.mean((reconstruction - x) ** 2) * (INPUT_HEIGHT * INPUT_WIDTH)
    if kl_weight:
        kl = -0.5 * torch.mean(1 + z_log_var - z_mean**2 - torch.exp(z_log_var))
        loss = loss + kl_weight * kl
    return loss


def train_selforacle(
    inputs: torch.Tensor,
    training: SelfOracleTraining,
    config: SelfOracleConfig | None = None,
    on_epoch: Callable[[int, float], None] | None = None,
) -> tuple[SelfOracleVAE, list[float]]:
    """Train a VAE on nominal frames.

    Args:
        inputs: ``(N, 38400)`` float32 in [0, 1] (see :func:`preprocess_selforacle`), or uint8
            pixels (:func:`selforacle_pixels`), scaled batch by batch (a quarter of the memory).
        training: epochs, batch size, learning rate, KL weight, seed.
        config: architecture.
        on_epoch: called with (epoch, mean loss) after every epoch (progress bars).

    Returns:
        The trained model (eval mode) and the mean loss of every epoch.
    """
    if inputs.ndim != 2 or inputs.shape[1] != INPUT_SIZE or len(inputs) == 0:
        raise ConfigError(
            f"expected (N, {INPUT_SIZE}) training inputs with N >= 1, got {tuple(inputs.shape)}"
        )
    torch.manual_seed(training.seed)  # initial weights
    model = SelfOracleVAE(config)
    generator = torch.Generator().manual_seed(training.seed)
    optimiser = torch.optim.Adam(model.parameters(), lr=training.learning_rate)
    losses: list[float] = []
    n = len(inputs)
    model.train()
    for epoch in range(training.epochs):
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, training.batch_size):
            batch = inputs[order[start : start + training.batch_size]]
            if batch.dtype == torch.uint8:
                batch = batch.float().div_(255.0)
            optimiser.zero_grad(set_to_none=True)
            loss = vae_loss(model, batch, training.kl_weight, generator)
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(batch)
        mean = total / n
        if not math.isfinite(mean):
            raise ConfigError(
                f"SelfOracle training diverged at epoch {epoch + 1} (loss {mean}); "
                "lower the learning rate"
            )
        losses.append(mean)
        if on_epoch is not None:
            on_epoch(epoch + 1, mean)
    model.eval()
    return model, losses
