"""``train selforacle``: the SelfOracle VAE from the camera frames of nominal logs."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench import __version__
from workbench.errors import ConfigError, InputError, SettingError
from workbench.io import channels
from workbench.io.atomic import sha256_file
from workbench.io.mcap_log import LogReader
from workbench.progress import progress_bar


@dataclass
class SelfOracleTrainResult:
    out: Path
    n_frames: int
    losses: list[float]
    seconds: float


def train_selforacle_from_logs(
    logs: Sequence[str | Path],
    out: str | Path,
    *,
    epochs: int = 10,
    seed: int = 0,
    batch_size: int = 64,
    learning_rate: float = 1e-4,
    kl_weight: float = 0.0,
    every: int = 1,
    threads: int = 1,
    quiet: bool = True,
) -> SelfOracleTrainResult:
    """Train the VAE on every ``every``-th camera frame of ``logs`` and write the checkpoint
    (``kl_weight``: see :class:`~workbench.models.selforacle.SelfOracleTraining`).

    Logs whose ``simulation`` record says ``anomalous`` are refused: SelfOracle learns what
    nominal driving looks like.
    """
    import torch

    from workbench.models.checkpoints import save_checkpoint
    from workbench.models.selforacle import (
        SelfOracleConfig,
        SelfOracleTraining,
        selforacle_pixels,
        train_selforacle,
    )

    if not logs:
        raise ConfigError("no training logs given")
    if every < 1:
        raise SettingError("every", f"{{every}} must be >= 1, got {every}")
    training = SelfOracleTraining(
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        kl_weight=kl_weight,
        seed=seed,
    )
    started = time.perf_counter()
    torch.set_num_threads(threads)
    pixels: list[np.ndarray] = []
    sources: list[dict[str, Any]] = []
    for path in map(Path, logs):
        with LogReader(path) as log:
            info = log.simulation()
            if info.role != "nominal":
                raise InputError(
                    f"{path}: role '{info.role}'; SelfOracle trains on nominal logs only"
                )
            count = 0
            for batch in log.iter_camera(batch_size=256):
                keep = batch.frame % every == 0
                if keep.any():
                    frames = batch.decode(f"{path}: {channels.CAMERA}")[keep]
                    pixels.append(selforacle_pixels(frames))
                    count += int(keep.sum())
        sources.append({"name": path.name, "sha256": sha256_file(path), "frames": count})
    inputs = torch.from_numpy(np.concatenate(pixels))
    config = SelfOracleConfig()
    with progress_bar(epochs, f"train selforacle ({len(inputs)} frames)", quiet=quiet) as advance:
        model, losses = train_selforacle(
            inputs, training, config, on_epoch=lambda _e, _l: advance(1)
        )
    card = {
        "architecture": "selforacle",
        "config": config.to_dict(),
        "preprocessing": "whole frame, resized to 80x160 RGB, [0, 1], flattened",
        "training": asdict(training),
        "training_data": sources,
        "losses": losses,
        "workbench_version": __version__,
    }
    path = save_checkpoint(model, out, card)
    return SelfOracleTrainResult(
        out=path, n_frames=len(inputs), losses=losses, seconds=time.perf_counter() - started
    )
