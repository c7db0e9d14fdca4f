"""What every scorer shares: the protocol, the per-frame result and the sample reduction.

A scorer is built from a frozen configuration and model files, takes batches of decoded camera
frames (numpy ``(B, H, W, 3)`` RGB uint8, in log order) and returns, per frame, one
:class:`FrameScores` per output. Most scorers have one output (key ``""``); ThirdEye has two
(``"avg"`` and ``"avg_grad"``). Every score is "higher = more likely to misbehave".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from workbench.errors import ConfigError

MAIN_OUTPUT = ""


@dataclass(frozen=True)
class FrameScores:
    """One output of a scorer on a batch of ``B`` frames.

    Attributes:
        score: ``(B,)`` float64, finite and >= 0, higher = more uncertain / more anomalous.
        mean: ``(B,)`` mean predicted steering over the samples or members (stochastic scorers).
        variance: ``(B,)`` variance of the predictions (stochastic scorers; equals ``score``).
        std: ``(B,)`` standard deviation of the predictions.
        n_samples: samples (MC-Dropout) or members (ensemble) behind each statistic.
        maps: ``(B, h, w)`` float32 maps in [0, 1] (ThirdEye attention), or None.
    """

    score: np.ndarray
    mean: np.ndarray | None = None
    variance: np.ndarray | None = None
    std: np.ndarray | None = None
    n_samples: int | None = None
    maps: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.score)

    def fields(self) -> dict[str, np.ndarray]:
        """The per-frame statistics beside the score that are present (mean, variance, std)."""
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name in ("mean", "variance", "std") and getattr(self, f.name) is not None
        }

    @staticmethod
    def concat(parts: list[FrameScores]) -> FrameScores:
        """Join the results of consecutive batches."""
        if not parts:
            return FrameScores(score=np.zeros(0))

        def cat(name: str) -> np.ndarray | None:
            values = [getattr(p, name) for p in parts]
            return None if values[0] is None else np.concatenate(values)

        return FrameScores(
            score=cat("score"),
            mean=cat("mean"),
            variance=cat("variance"),
            std=cat("std"),
            n_samples=parts[0].n_samples,
            maps=cat("maps"),
        )


def sample_statistics(predictions: np.ndarray, ddof: int = 0) -> FrameScores:
    """The shared reduction of stochastic scorers: predictions -> per-frame statistics.

    Args:
        predictions: ``(B, S)`` steering predictions, S samples (MC-Dropout) or members (ensemble).
        ddof: delta degrees of freedom of the variance (0 = population variance, as the upstream
            online code; the upstream offline ensemble evaluation used 1).

    Returns:
        :class:`FrameScores` with ``score = variance``, ``mean``, ``variance``, ``std`` and
        ``n_samples = S``.

    Example:
        >>> sample_statistics(np.array([[0.0, 1.0]])).variance
        array([0.25])
    """
    values = np.asarray(predictions, dtype=np.float64)
    if values.ndim != 2:
        raise ConfigError(f"expected (frames, samples) predictions, got shape {values.shape}")
    n = values.shape[1]
    if n - ddof < 1:
        raise ConfigError(f"variance with ddof={ddof} needs more than {ddof} samples, got {n}")
    mean = values.mean(axis=1)
    variance = np.sum((values - mean[:, None]) ** 2, axis=1) / (n - ddof)
    return FrameScores(
        score=variance, mean=mean, variance=variance, std=np.sqrt(variance), n_samples=n
    )


@runtime_checkable
class Scorer(Protocol):
    """A misbehaviour scorer.

    Attributes:
        name: registry name (``deep_ensemble``, ...).
        config: its frozen configuration.
        outputs: names of its outputs (``("",)`` for one score; ThirdEye ``("avg", "avg_grad")``).
    """

    name: str
    config: Any
    outputs: tuple[str, ...]

    def reset(self) -> None:
        """Forget the state carried between frames and reseed: call at the start of every log."""
        ...

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Score a batch of consecutive frames.

        Args:
            frames: ``(B, H, W, 3)`` RGB uint8.

        Returns:
            One :class:`FrameScores` of length ``B`` per output name.
        """
        ...


@dataclass(frozen=True)
class BenchCase:
    """One configuration of a registered scorer that ``workbench bench scorers`` times.

    Each scorer module declares its cases (``BENCH_CASES``) and its registry entry lists them;
    the benchmark builds each with :meth:`BenchableScorer.with_random_weights` (the cost does not
    depend on the weights).

    Attributes:
        name: row label of the table (``de5``, ``de5_loop``, ``mcd_s32``); unique within a set.
        config: the scorer's config (its class tells the registry which scorer it is).
        size: what the cost scales with, for the table: members, samples or noisy copies.
        full: part of the full benchmark.
        quick: part of the quick benchmark (``--quick``: CI and the tests).
        baseline: the name of the case this one is a faster way of computing (the reference
            loop ``de5_loop`` of ``de5`` and ``de5_fused``); the benchmark reports the speedup
            over it when both were measured. None: no baseline.
    """

    name: str
    config: Any
    size: int = 0
    full: bool = True
    quick: bool = False
    baseline: str | None = None

    @property
    def fused(self) -> bool:
        """False for a scorer's reference loop (a config with ``fused=False``)."""
        return bool(getattr(self.config, "fused", True))


@runtime_checkable
class BenchableScorer(Scorer, Protocol):
    """What the benchmark needs of a scorer beside :class:`Scorer`."""

    @classmethod
    def with_random_weights(cls, config: Any) -> BenchableScorer:
        """The scorer of ``config`` on randomly initialised models (seed torch beforehand)."""
        ...

    def flops_per_frame(self) -> int:
        """Multiply-add FLOPs per frame of the convolutions and dense layers (x2 per MAC)."""
        ...

    def model_bytes(self) -> int:
        """fp32 bytes of the networks the scorer loads (checkpoint sizes, not fused copies)."""
        ...


def check_frames(frames: np.ndarray) -> np.ndarray:
    """Raise a clear error unless ``frames`` is a ``(B, H, W, 3)`` uint8 batch."""
    if (
        not isinstance(frames, np.ndarray)
        or frames.ndim != 4
        or frames.shape[-1] != 3
        or frames.dtype != np.uint8
    ):
        shape = getattr(frames, "shape", None)
        raise ConfigError(
            "a scorer takes a (B, H, W, 3) uint8 RGB batch, "
            f"got {shape} {getattr(frames, 'dtype', type(frames))}"
        )
    return frames


class SingleCheckpointScorer:
    """What scorers built on one checkpoint (``config.model``) share: finding and loading it.

    Subclasses set ``architecture`` (the model card's, checked on load), ``model_description``
    and ``train_hint`` (the command that makes a missing checkpoint), and take
    ``(config, model)`` in ``__init__``.
    """

    architecture: ClassVar[str]
    model_description: ClassVar[str]
    train_hint: ClassVar[str]
    model_hint: ClassVar[str | None] = None  # what a missing checkpoint's error says instead

    @classmethod
    def checkpoint(cls, config: Any, root: Path | None) -> Path:
        """The weights file ``config.model`` names (see :func:`model_file` for ``root``)."""
        found = model_file(
            config.model, root, cls.model_description, cls.train_hint, hint=cls.model_hint
        )
        return found.with_suffix(".safetensors")

    @classmethod
    def from_files(cls, config: Any, root: Path | None) -> Any:
        """Load the checkpoint and build the scorer."""
        from workbench.models.checkpoints import load_checkpoint

        model, _card = load_checkpoint(cls.checkpoint(config, root), expect=cls.architecture)
        return cls(config, model)  # type: ignore[call-arg]

    @classmethod
    def model_paths(cls, config: Any, root: Path | None) -> list[Path]:
        """The model files ``config`` selects (without loading them)."""
        return [cls.checkpoint(config, root)]

    def model_bytes(self) -> int:
        """fp32 bytes of the checkpoint's parameters."""
        return sum(p.numel() * p.element_size() for p in self.model.parameters())  # type: ignore[attr-defined]


def model_file(
    path: str | Path, root: Path | None, what: str, how: str, *, hint: str | None = None
) -> Path:
    """Resolve a model path (``sample:NAME``, shipped, relative to ``root`` or the current folder:
    :func:`workbench.resources.resolve_model`); a missing one is a
    :class:`~workbench.errors.ModelError` that says which command makes it (``how``), or
    ``hint`` when given."""
    from workbench.errors import ModelError, link_loop, no_such
    from workbench.resources import resolve_model

    resolved = resolve_model(path, root)
    if link_loop(resolved) is not None:
        raise ModelError(no_such(resolved, what))
    if not resolved.exists() and not resolved.with_suffix(".safetensors").exists():
        advice = hint or f"make it with `{how}` or pass model=PATH"
        raise ModelError(f"{resolved}: no {what} there; {advice}")
    return resolved
