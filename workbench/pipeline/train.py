"""``train dave2``: DAVE-2 models (single, ensemble, MC-Dropout, mutants) from nominal logs.

Reads camera frames and the expert's steering from simulation logs, trains with
:func:`workbench.models.training.train_dave2`, and writes checkpoints in the format of
:mod:`workbench.models.checkpoints`: one ``.safetensors`` + ``.json`` card for one model, or a
folder ``member_00 .. member_{N-1}`` plus ``ensemble.json`` for ``members > 1``. Also what the
other ``train`` verbs read through it: the training data, and the nominal features the
single-pass fits (``train laplace``, ``train feature-knn``) start from.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench import __version__
from workbench.errors import ConfigError, InputError, LogFormatError, SettingError
from workbench.io import channels
from workbench.io.atomic import atomic_path, sha256_file
from workbench.io.frame_table import read_frame_table
from workbench.io.mcap_log import LogReader

if TYPE_CHECKING:  # keeps torch out of importing this module
    from workbench.models.training import EpochRecord, TrainResult


@dataclass(frozen=True)
class TrainingData:
    """Training samples gathered from logs: crops ``(N, 80, 160, 3)`` uint8 RGB and ``(N,)``
    steering."""

    images: np.ndarray
    steering: np.ndarray
    sources: list[dict[str, Any]] = field(
        default_factory=list
    )  # per log: path name, sha256, frames used

    def __post_init__(self) -> None:
        if len(self.images) != len(self.steering):
            raise ConfigError(f"{len(self.images)} images but {len(self.steering)} steering labels")


@dataclass(frozen=True)
class Dave2TrainOptions:
    """What ``workbench train dave2`` was asked for, beyond the training recipe."""

    members: int = 1
    seed: int = 0
    dropout: float = 0.0
    activation: str = "relu"
    mutant: str | None = None  # OP:PARAM
    every: int = 1  # use every k-th frame of each log
    threads: int = 1

    def __post_init__(self) -> None:
        if self.members < 1:
            raise SettingError("members", f"{{members}} must be at least 1, got {self.members}")
        if self.every < 1:
            raise SettingError("every", f"{{every}} must be at least 1, got {self.every}")
        if self.threads < 1:
            raise SettingError("threads", f"{{threads}} must be at least 1, got {self.threads}")


@dataclass
class Dave2TrainResult:
    """What a training run wrote."""

    out: Path
    checkpoints: list[Path]
    val_losses: list[float]
    epochs: list[int]
    n_samples: int
    seconds: float


def load_training_data(
    logs: Sequence[str | Path], *, every: int = 1, skip_off_track: bool = True
) -> TrainingData:
    """Crops and steering of every ``every``-th camera frame of each log.

    Frames without a steering sample, and (``skip_off_track``) frames flagged off-track, are left
    out: the network should learn the expert's recovery, not its failures.
    """
    from workbench.models.preprocessing import crop_resize

    if not logs:
        raise ConfigError("no training logs given")
    images: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    sources: list[dict[str, Any]] = []
    for log_path in logs:
        log_path = Path(log_path)
        table = read_frame_table(log_path).df
        steering = table[channels.SCALAR_COLUMNS[channels.STEERING]].to_numpy()
        off_track = table[channels.FLAG_COLUMNS[channels.OFF_TRACK]].fill_null(False).to_numpy()
        mask = ~np.isnan(steering.astype(np.float64))
        if skip_off_track:
            mask &= ~off_track.astype(bool)
        selected = np.zeros(len(table), dtype=bool)
        selected[::every] = True
        mask &= selected
        if not mask.any():
            raise LogFormatError(
                f"{log_path}: no usable training frame "
                f"(need camera frames with {channels.STEERING} samples, not off-track)"
            )
        with LogReader(log_path) as log:
            for batch in log.iter_camera(batch_size=256):
                keep = mask[batch.frame]
                if not keep.any():
                    continue
                jpegs = [j for j, k in zip(batch.jpeg, keep, strict=True) if k]
                subset = type(batch)(batch.frame[keep], batch.t_ns[keep], jpegs)
                frames = subset.decode(str(log_path))
                images.extend(crop_resize(frame) for frame in frames)
                labels.append(steering[subset.frame].astype(np.float32))
        sources.append(
            {"log": log_path.name, "sha256": sha256_file(log_path), "frames": int(mask.sum())}
        )
    return TrainingData(np.stack(images), np.concatenate(labels), sources)


@contextlib.contextmanager
def _progress(quiet: bool, total_epochs: int, members: int) -> Iterator[Any]:
    """A rich bar per member showing epoch, step and the running loss.

    Yields ``(on_step, on_epoch, start_member)``.
    """
    if quiet:
        yield (None, None, lambda index: None)
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    columns = (
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
    )
    state: dict[str, Any] = {"task": None, "running": 0.0, "count": 0, "val": float("nan")}
    with Progress(*columns, console=console) as progress:

        def start_member(index: int) -> None:
            label = f"member {index + 1}/{members}" if members > 1 else "dave2"
            state.update(task=progress.add_task(label, total=None, status=""), running=0.0, count=0)

        def on_step(epoch: int, step: int, steps: int, loss: float) -> None:
            task = state["task"]
            if step == 1:
                state.update(running=0.0, count=0)
                progress.update(task, total=steps * total_epochs)
            state["running"] += loss
            state["count"] += 1
            progress.update(
                task,
                advance=1,
                status=f"epoch {epoch} loss {state['running'] / state['count']:.4f} "
                f"val {state['val']:.4f}",
            )

        def on_epoch(record: EpochRecord) -> None:
            state["val"] = record.val_loss
            mark = "*" if record.improved else ""
            status = (
                f"epoch {record.epoch} loss {record.train_loss:.4f} val {record.val_loss:.4f}{mark}"
            )
            progress.update(state["task"], status=status)
            if not console.is_terminal:  # a log file gets one line per epoch instead of a live bar
                console.print(
                    f"{progress.tasks[state['task']].description}: {status} "
                    f"({record.seconds:.1f} s)"
                )

        yield (on_step, on_epoch, start_member)


def model_card(
    *,
    model_config: Any,
    train_config: Any,
    result: TrainResult,
    data: TrainingData,
    options: Dave2TrainOptions,
    member: int | None,
    seed: int,
) -> dict[str, Any]:
    """The JSON card written beside the weights."""
    import torch

    from workbench.models.preprocessing import DESCRIPTION

    return {
        "architecture": "dave2",
        "config": model_config.to_dict(),
        "preprocessing": DESCRIPTION,
        "training": {**train_config.to_dict(), **result.summary()},
        "val_loss": result.best_val_loss,
        "seed": seed,
        "member": member,
        "mutant": options.mutant,
        "data": data.sources,
        "n_samples": int(len(data.images)),
        "every": options.every,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "workbench_version": __version__,
        "torch_version": torch.__version__,
        "python": platform.python_version(),
    }


def _member_path(out: Path, index: int, ensemble: bool) -> Path:
    """Where member ``index`` is saved: inside the ensemble folder, or ``out`` itself."""
    return out / f"member_{index:02d}.safetensors" if ensemble else out.with_suffix(".safetensors")


def _write_ensemble_summary(
    out: Path,
    checkpoints: list[Path],
    val_losses: list[float],
    options: Dave2TrainOptions,
    model_config: dict[str, Any],
) -> None:
    """``ensemble.json`` beside the members: their files, seeds, losses and the shared config."""
    summary = {
        "architecture": "dave2",
        "members": [p.name for p in checkpoints],
        "seeds": [options.seed + i for i in range(options.members)],
        "val_losses": val_losses,
        "mutant": options.mutant,
        "config": model_config,
    }
    with atomic_path(out / "ensemble.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")


def train_dave2_models(
    logs: Sequence[str | Path],
    out: str | Path,
    options: Dave2TrainOptions,
    train_config: Any = None,
    *,
    quiet: bool = False,
    data: TrainingData | None = None,
) -> Dave2TrainResult:
    """Train ``options.members`` DAVE-2 networks (seeds ``seed, seed+1, ...``) and save them.

    ``out`` is the checkpoint path (``.safetensors`` added) for one member, or the ensemble
    folder for several. ``data`` skips reading the logs (already loaded).
    """
    import torch

    from workbench.models.checkpoints import save_checkpoint
    from workbench.models.dave2 import Dave2Config
    from workbench.models.mutants import Mutant
    from workbench.models.training import TrainConfig, train_dave2

    started = time.perf_counter()
    torch.set_num_threads(options.threads)
    train_config = train_config or TrainConfig(seed=options.seed)
    model_config = Dave2Config(dropout_rate=options.dropout, activation=options.activation)
    if options.mutant:
        model_config, train_config = Mutant.parse(options.mutant).apply(model_config, train_config)
    if data is None:
        data = load_training_data(logs, every=options.every)
    out = Path(out)
    ensemble = options.members > 1
    if ensemble and out.suffix == ".safetensors":
        raise SettingError(
            "out",
            f"{{out}} {out}: an ensemble of {options.members} is a folder, not a .safetensors file",
        )
    checkpoints: list[Path] = []
    val_losses: list[float] = []
    epochs: list[int] = []
    with _progress(quiet, train_config.epochs, options.members) as (
        on_step,
        on_epoch,
        start_member,
    ):
        for index in range(options.members):
            seed = options.seed + index
            config = replace(train_config, seed=seed)
            start_member(index)
            result = train_dave2(
                data.images, data.steering, config, model_config, on_step=on_step, on_epoch=on_epoch
            )
            card = model_card(
                model_config=model_config,
                train_config=config,
                result=result,
                data=data,
                options=options,
                member=index if ensemble else None,
                seed=seed,
            )
            target = _member_path(out, index, ensemble)
            checkpoints.append(save_checkpoint(result.model, target, card))
            val_losses.append(result.best_val_loss)
            epochs.append(len(result.history))
    if ensemble:
        _write_ensemble_summary(out, checkpoints, val_losses, options, model_config.to_dict())
    return Dave2TrainResult(
        out, checkpoints, val_losses, epochs, int(len(data.images)), time.perf_counter() - started
    )


@dataclass(frozen=True)
class DriveCheck:
    """How a model drove a closed-loop check run (no log is written)."""

    model: str
    laps: float
    frames: int
    failures: int
    failure_frames: tuple[int, ...]
    laps_before_first_failure: float  # all laps when it never failed
    mean_abs_cte: float
    max_abs_cte: float
    seconds: float


def drive_check(
    model: str | Path,
    *,
    laps: float = 1.0,
    track: str = "lake",
    condition: str = "nominal",
    seed: int = 0,
) -> DriveCheck:
    """Drive ``model`` for ``laps`` laps in the built-in simulator (cruising speed) and report
    its failures: the "does it still drive" check of mutants and of the nominal model."""
    from workbench.models.driving import load_driver
    from workbench.sim.episode import EpisodeSpec, build_simulator, run_episode

    started = time.perf_counter()
    spec = EpisodeSpec(track=track, condition=condition, seed=seed, laps=laps)
    driver = load_driver(model)
    sim = build_simulator(spec)
    result = run_episode(spec, driver, simulator=sim)
    frames_per_lap = sim.track.length / spec.speed * spec.fps
    before = result.failure_frames[0] / frames_per_lap if result.failures else result.laps
    return DriveCheck(
        model=str(model),
        laps=result.laps,
        frames=result.frames,
        failures=result.failures,
        failure_frames=result.failure_frames,
        laps_before_first_failure=min(before, result.laps),
        mean_abs_cte=result.mean_abs_cte,
        max_abs_cte=result.max_abs_cte,
        seconds=time.perf_counter() - started,
    )


# ---------------------------------------------------------------------------------------------
# What the single-pass fits (train laplace, train feature-knn) share


@dataclass
class SinglePassFitResult:
    """What a fit wrote: the file, the frames it saw, the fitted numbers for the message."""

    out: Path
    n_frames: int
    seconds: float
    details: dict[str, Any]


@dataclass(frozen=True)
class NominalFeatures:
    """The driving model and the features of nominal frames a single-pass fit starts from."""

    driver: Any
    driver_card: dict[str, Any]
    steering: np.ndarray  # (N,) recorded steering, the targets
    features: np.ndarray  # (N, D) float32
    sources: list[dict[str, Any]]


def nominal_features(
    logs: Sequence[str | Path], driver: str, layer: str, every: int, what: str, quiet: bool
) -> NominalFeatures:
    """The driving model and the ``layer`` features of every ``every``-th on-track frame of the
    nominal ``logs`` (an anomalous log is an :class:`InputError`)."""
    import torch

    from workbench.models.checkpoints import checkpoint_sha256, load_checkpoint
    from workbench.models.features import forward_with_features
    from workbench.models.preprocessing import small_batch_to_tensor
    from workbench.progress import progress_bar
    from workbench.resources import portable_model_name
    from workbench.scoring.base import model_file

    if every < 1:
        raise SettingError("every", f"{{every}} must be >= 1, got {every}")
    for path in map(Path, logs):
        with LogReader(path) as log:
            role = log.simulation().role
        if role != "nominal":
            raise InputError(f"{path}: role '{role}'; {what} fits on nominal logs only")
    weights = model_file(driver, None, "DAVE-2 checkpoint", "workbench train dave2 ...")
    weights = weights.with_suffix(".safetensors")
    model, card = load_checkpoint(weights, expect="dave2")
    data = load_training_data(logs, every=every)
    model.eval()
    batches = range(0, len(data.images), 256)
    parts = []
    with (
        progress_bar(
            len(batches), f"{what} features ({len(data.images)} frames)", quiet=quiet
        ) as advance,
        torch.inference_mode(),
    ):
        for start in batches:
            x = small_batch_to_tensor(data.images[start : start + 256])
            parts.append(forward_with_features(model, x, layer)[1].numpy())
            advance(1)
    driver_card = {
        "model": portable_model_name(weights),
        "sha256": checkpoint_sha256(weights),
        "config": card.get("config", {}),
    }
    return NominalFeatures(
        model, driver_card, data.steering.astype(np.float64), np.concatenate(parts), data.sources
    )


def single_pass_card(
    architecture: str, found: NominalFeatures, layer: str, every: int
) -> dict[str, Any]:
    """The card of a fitted head: what it was fitted on, with which model and preprocessing."""
    from workbench.models.preprocessing import DESCRIPTION

    return {
        "architecture": architecture,
        "driver": found.driver_card,
        "layer": layer,
        "every": every,
        "preprocessing": DESCRIPTION,
        "training_data": found.sources,
        "workbench_version": __version__,
    }
