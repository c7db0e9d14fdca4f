"""The thresholds of a set of nominal window aggregates: the paper's Gamma fit and the
distribution-free split-conformal quantile (the two methods of
:data:`workbench.evaluation.calibration.METHODS`).

Both protocols (``shared/design/PROTOCOL.md``) fit the same thing: a Gamma distribution with the
location fixed at 0 to the non-zero window aggregates of the nominal simulations of a benchmark;
the threshold of a confidence level is that distribution's quantile. Scores are uncertainties:
higher = more uncertain. What is compared with the threshold, and how, is
:mod:`workbench.evaluation.calibration`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from workbench.errors import CalibrationError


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
    return float(
        gamma.ppf(
            confidence,
            shape,
            loc=0.0,  # pragma: no mutate (loc=0 is ppf's default; spelled out like floc=0)
            scale=scale,
        )
    )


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
    # equivalent without dtype for numeric aggregates: every check and the fit read numbers
    values = np.asarray(aggregates, dtype=np.float64).ravel()  # pragma: no mutate
    if np.isnan(values).any():
        raise CalibrationError(
            f"cannot fit a threshold{label}: {int(np.isnan(values).sum())} aggregates are NaN"
        )
    if (values < 0).any():
        raise CalibrationError(
            f"cannot fit a threshold{label}: a Gamma fit needs scores >= 0,"
            f" found minimum {values.min():.6g}"
        )
    nonzero = values[values != 0]
    if np.unique(nonzero).size < 2:
        raise CalibrationError(
            f"cannot fit a threshold{label}: need at least two distinct non-zero window"
            f" aggregates, found {np.unique(nonzero).size} among {values.size} windows"
            " (all-zero or constant scores?)"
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


# ---------------------------------------------------------------------------------------------
# the split-conformal threshold


def conformal_rank(n: int, confidence: float) -> int:
    """The rank ``ceil((n + 1) * confidence)`` of the split-conformal quantile among ``n``
    calibration values (``confidence = 1 - alpha``); it may exceed ``n``."""
    _check_confidence(confidence)
    # the tolerance keeps a product that is an integer in exact arithmetic (1000 * 0.999) from
    # being rounded up by the floating-point error
    return int(np.ceil((n + 1) * confidence - 1e-9))


def conformal_threshold(values: np.ndarray, confidence: float) -> float:
    """The split-conformal threshold: the ``ceil((n + 1)(1 - alpha))``-th smallest of ``n``
    nominal window aggregates, ``alpha = 1 - confidence``.

    Under exchangeability of the calibration windows and a new nominal window ``V``,
    ``P(V > threshold) <= alpha`` whatever their distribution (Vovk et al. 2005; Lei et al.
    2018, split conformal). When the rank exceeds ``n`` (fewer than ``confidence / (1 -
    confidence)`` windows) no calibration value is high enough to carry the guarantee: the
    threshold is ``+inf`` (never alarms), which is the only threshold that keeps it; the online
    monitor refuses such a threshold with an error that says how many windows it needs.

    Args:
        values: nominal window aggregates; NaN (windows without score) are left out.
        confidence: ``1 - alpha``, in (0, 1).

    Raises:
        CalibrationError: a confidence outside (0, 1), or no finite value.
    """
    # window aggregates are float arrays already: the dtype only states it
    values = np.asarray(values, dtype=float)  # pragma: no mutate
    values = np.sort(values[np.isfinite(values)])
    if values.size == 0:
        raise CalibrationError("conformal threshold: no finite nominal window aggregate")
    rank = conformal_rank(values.size, confidence)
    return float("inf") if rank > values.size else float(values[rank - 1])


def windows_needed(confidence: float) -> int:
    """The fewest calibration windows with a finite conformal threshold at ``confidence``."""
    # an estimate from below: a lower start only costs steps of the loop, which finds the same n
    n = max(1, int(np.ceil(confidence / (1 - confidence) - 1e-6)))  # pragma: no mutate
    while conformal_rank(n, confidence) > n:
        n += 1
    return n
