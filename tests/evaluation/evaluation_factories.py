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


def where(**columns: object) -> pl.Expr:
    """Rows whose columns hold the given values (None: the column is null)."""
    return pl.all_horizontal(
        [pl.col(c).is_null() if v is None else pl.col(c) == v for c, v in columns.items()]
    )


def nominal_scores(n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """Positive, varied nominal scores (a Gamma fit succeeds on their windows)."""
    return np.random.default_rng(seed).gamma(4.0, 0.25 * scale, size=n)


ALARM = 1000.0  # far above any threshold at confidence 0.99999


def two_benchmark_campaign() -> pl.DataFrame:
    """Two benchmarks at 10 fps, each with a 30-window nominal run that does not alarm at
    confidence 0.99999; anomalous scores are 0 or ``ALARM``.

    x1 (x, 20 s): onsets at 5 s and 15 s; alarms in [4, 5) s (the first failure at TTF 1)
    and in [0, 1) s (a false alarm). x2 (x, 10 s): no failure, no alarm. y1 (y, 10 s): onset at
    5 s, alarms over [3, 5) s (detected at TTF 1 and 2).

    Eligible windows (no off-track frame, not within 3 s before the next onset): x1: 0, 1,
    6..11, 16..19 (12, one alarming: FP 1, TN 11); x2: all 10 (TN 10); y1: 0, 1, 6..9 (TN 6).
    """
    x1 = np.zeros(200)
    x1[0:10] = ALARM
    x1[40:50] = ALARM
    y1 = np.zeros(100)
    y1[30:50] = ALARM
    return pl.concat(
        [
            make_frames("nom-x", scores=nominal_scores(300, seed=1), benchmark="x", role="nominal"),
            make_frames("nom-y", scores=nominal_scores(300, seed=2), benchmark="y", role="nominal"),
            make_frames("x1", scores=x1, benchmark="x", onsets=[50, 150]),
            make_frames("x2", scores=np.zeros(100), benchmark="x"),
            make_frames("y1", scores=y1, benchmark="y", onsets=[50]),
        ]
    )
