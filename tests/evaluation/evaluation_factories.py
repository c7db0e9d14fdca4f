"""In-memory long frame tables for the evaluation tests (what FrameTable.with_identity() gives)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl


def make_frames(
    name: str,
    *,
    scores: dict[str, Sequence[float]] | Sequence[float],
    benchmark: str = "bench",
    role: str = "anomalous",
    fps: float = 10.0,
    onsets: Sequence[int] = (),
    run: int = 1,
) -> pl.DataFrame:
    """One simulation: frames at ``fps``, off-track for ``run`` frames from each onset."""
    if not isinstance(scores, dict):
        scores = {"s": scores}
    n = len(next(iter(scores.values())))
    off = np.zeros(n, dtype=bool)
    for onset in onsets:
        off[onset : onset + run] = True
    return pl.DataFrame(
        {
            "simulation": [name] * n,
            "benchmark": [benchmark] * n,
            "role": [role] * n,
            "frame": np.arange(n, dtype=np.int64),
            "t_ns": np.round(np.arange(n) * 1e9 / fps).astype(np.int64),
            "off_track": off,
            **{f"score:{k}": np.asarray(v, dtype=np.float64) for k, v in scores.items()},
        }
    )


def nominal_scores(n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """Positive, varied nominal scores (a Gamma fit succeeds on their windows)."""
    return np.random.default_rng(seed).gamma(4.0, 0.25 * scale, size=n)
