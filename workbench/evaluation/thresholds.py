"""Calibration: window aggregates of nominal scores and the Gamma-fitted threshold.

Both protocols (``shared/design/PROTOCOL.md``) fit the same thing: a Gamma distribution with the
location fixed at 0 to the non-zero window aggregates of the nominal simulations of a benchmark;
the threshold of a confidence level is that distribution's quantile. Scores are uncertainties:
higher = more uncertain, an alarm is a score at or above the threshold.

The online monitor and the viewer use :func:`window_aggregates` and :func:`fit_gamma_threshold`
directly, and :func:`threshold_for` to pick one threshold out of a ``thresholds`` table.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import polars as pl

from workbench.errors import CalibrationError

AGGREGATIONS = ("max", "mean")
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class GammaThreshold:
    """A fitted Gamma(shape, scale, loc=0) and its quantile at one confidence level.

    Attributes:
        threshold: ``scipy.stats.gamma.ppf(confidence, shape, loc=0, scale=scale)``; a score
            ``>= threshold`` raises an alarm.
        shape: fitted shape parameter ``a``.
        scale: fitted scale parameter.
        n: number of non-zero aggregates the fit used.
        confidence: the confidence level of ``threshold``.
    """

    threshold: float
    shape: float
    scale: float
    n: int
    confidence: float

    def at(self, confidence: float) -> GammaThreshold:
        """The same fit at another confidence level (no refit)."""
        return GammaThreshold(
            _ppf(confidence, self.shape, self.scale), self.shape, self.scale, self.n, confidence
        )


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise CalibrationError(f"confidence must lie strictly between 0 and 1, got {confidence}")


def _ppf(confidence: float, shape: float, scale: float) -> float:
    from scipy.stats import gamma

    _check_confidence(confidence)
    return float(gamma.ppf(confidence, shape, loc=0.0, scale=scale))


def fit_gamma_threshold(
    aggregates: np.ndarray, confidence: float, *, where: str = ""
) -> GammaThreshold:
    """Fit ``Gamma(loc=0)`` to the non-zero aggregates and take its ``confidence`` quantile.

    Args:
        aggregates: ``(n,)`` window aggregates of nominal scores (higher = more uncertain).
            Zeros are removed before the fit (as the replication package does); NaN is an error.
        confidence: quantile level in (0, 1), e.g. 0.95.
        where: what is being calibrated (scorer, benchmark, simulations), for error messages.

    Returns:
        The fit and its threshold.

    Raises:
        CalibrationError: fewer than two distinct non-zero aggregates, NaN or negative values,
            or a fit that fails or gives non-finite parameters.
    """
    from scipy.stats import gamma

    _check_confidence(confidence)
    label = f" ({where})" if where else ""
    values = np.asarray(aggregates, dtype=np.float64).ravel()
    if np.isnan(values).any():
        raise CalibrationError(
            f"cannot fit a threshold{label}: {int(np.isnan(values).sum())} aggregates are NaN"
        )
    if (values < 0).any():
        raise CalibrationError(
            f"cannot fit a threshold{label}: a Gamma fit needs scores >= 0, found minimum {values.min():.6g}"
        )
    nonzero = values[values != 0]
    if np.unique(nonzero).size < 2:
        raise CalibrationError(
            f"cannot fit a threshold{label}: need at least two distinct non-zero window aggregates, "
            f"found {np.unique(nonzero).size} among {values.size} windows (all-zero or constant scores?)"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            shape, _loc, scale = gamma.fit(nonzero, floc=0)
    except Exception as error:  # scipy raises several types (FitError, ValueError, ...)
        raise CalibrationError(
            f"Gamma fit failed{label}: {type(error).__name__}: {error}"
        ) from None
    if not (np.isfinite(shape) and np.isfinite(scale) and shape > 0 and scale > 0):
        raise CalibrationError(f"Gamma fit failed{label}: shape={shape}, scale={scale}")
    return GammaThreshold(
        _ppf(confidence, float(shape), float(scale)),
        float(shape),
        float(scale),
        int(nonzero.size),
        confidence,
    )


@dataclass(frozen=True)
class WindowAggregates:
    """Scores aggregated over non-overlapping windows of simulation time.

    Attributes:
        index: ``(k,)`` window number ``floor((t_ns - start_ns) / window)``, increasing; windows
            without any (non-null) score are absent.
        start_ns: ``(k,)`` start of each window, ns.
        value: ``(k,)`` the aggregate (max or mean of the raw scores; higher = more uncertain).
        n_frames: ``(k,)`` number of scored frames in each window.
    """

    index: np.ndarray
    start_ns: np.ndarray
    value: np.ndarray
    n_frames: np.ndarray


def window_aggregates(
    t_ns: np.ndarray,
    scores: np.ndarray,
    *,
    window_s: float = 1.0,
    aggregation: str = "max",
    start_ns: int = 0,
) -> WindowAggregates:
    """Aggregate raw per-frame scores per non-overlapping window of simulation time.

    This is the window of the corrected (``workbench``) protocol: the same for nominal and
    anomalous runs, nothing smoothed, the last partial window kept.

    Args:
        t_ns: ``(n,)`` frame timestamps, ns since the start of the run, non-decreasing.
        scores: ``(n,)`` raw scores (higher = more uncertain); NaN = frame not scored.
        window_s: window length in seconds of simulation time.
        aggregation: ``"max"`` (default) or ``"mean"``.
        start_ns: time at which window 0 starts.

    Returns:
        The aggregates of every window that holds at least one scored frame.
    """
    if aggregation not in AGGREGATIONS:
        raise CalibrationError(
            f"aggregation must be one of {', '.join(AGGREGATIONS)}, got '{aggregation}'"
        )
    if window_s <= 0:
        raise CalibrationError(f"window length must be > 0 s, got {window_s}")
    t = np.asarray(t_ns, dtype=np.int64)
    s = np.asarray(scores, dtype=np.float64)
    if t.shape != s.shape:
        raise CalibrationError(f"t_ns and scores differ in length: {t.shape} vs {s.shape}")
    window_ns = window_s * NS_PER_S
    df = pl.DataFrame({"w": np.floor((t - start_ns) / window_ns).astype(np.int64), "s": s}).filter(
        pl.col("s").is_not_nan()
    )
    agg = pl.col("s").max() if aggregation == "max" else pl.col("s").mean()
    out = df.group_by("w", maintain_order=True).agg(agg.alias("v"), pl.len().alias("n")).sort("w")
    index = out["w"].to_numpy()
    return WindowAggregates(
        index=index,
        start_ns=(start_ns + index * window_ns).astype(np.int64),
        value=out["v"].to_numpy().astype(np.float64),
        n_frames=out["n"].to_numpy().astype(np.int64),
    )


def threshold_for(
    table: pl.DataFrame,
    scorer: str,
    benchmark: str,
    confidence: float,
    *,
    model: str | None = None,
    protocol: str | None = None,
) -> float:
    """Pick one threshold out of a ``thresholds`` table (see ``docs/evaluation.md``).

    Args:
        table: a ``thresholds`` table (``workbench.io.tables.load_thresholds``).
        scorer: scorer label.
        benchmark: benchmark name.
        confidence: confidence level, matched to 1e-12.
        model: restrict to this model (tables written by ``replicate``).
        protocol: restrict to this protocol when the table holds several.

    Raises:
        CalibrationError: no row, or several rows (say which column to restrict).
    """
    rows = table.filter(
        (pl.col("scorer") == scorer)
        & (pl.col("benchmark") == benchmark)
        & ((pl.col("confidence") - confidence).abs() < 1e-12)
    )
    if model is not None and "model" in rows.columns:
        rows = rows.filter(pl.col("model") == model)
    if protocol is not None:
        rows = rows.filter(pl.col("protocol") == protocol)
    if rows.height == 0:
        have = table.select("scorer", "benchmark", "confidence").unique().sort(pl.all())
        listed = ", ".join(f"{r[0]}/{r[1]}@{r[2]}" for r in have.iter_rows())
        raise CalibrationError(
            f"no threshold for scorer '{scorer}', benchmark '{benchmark}', confidence {confidence}"
            f" (available: {listed or 'none'})"
        )
    if rows.height > 1:
        extra = [
            c
            for c in ("model", "protocol", "aggregation")
            if c in rows.columns and rows[c].n_unique() > 1
        ]
        raise CalibrationError(
            f"{rows.height} thresholds match scorer '{scorer}', benchmark '{benchmark}', confidence "
            f"{confidence}; restrict by {', '.join(extra) or 'model/protocol'}"
        )
    return float(rows["threshold"][0])
