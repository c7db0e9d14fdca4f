"""Small statistical tools of the comparisons and of the held-out rates: Holm's step-down
adjustment, the Vargha-Delaney A12 effect size, a sign-flip permutation test and the Wilson
interval of a proportion (PROTOCOL.md, "Uncertainty and tests")."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

# Vargha and Delaney (2000): the A of the larger side at these bounds starts each label
A12_BOUNDS = ((0.56, "negligible"), (0.64, "small"), (0.71, "medium"))
# up to this many units every sign pattern is enumerated (2**16 patterns); beyond, a sample
EXACT_SIGN_FLIP_UNITS = 16
SIGN_FLIP_SAMPLES = 20_000
_Z95 = 1.959963984540054


def holm(p_values: np.ndarray) -> np.ndarray:
    """Holm's step-down adjustment of a family of p-values: the i-th smallest of the ``m``
    defined ones becomes ``max_{j <= i} min(1, (m - j + 1) p_(j))``; NaN stays NaN and does
    not count in ``m``."""
    p = np.asarray(p_values, dtype=np.float64)
    adjusted = np.full(p.shape, np.nan)
    defined = np.flatnonzero(~np.isnan(p))
    order = defined[np.argsort(p[defined], kind="stable")]
    m = order.size
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adjusted[order] = np.maximum.accumulate(scaled)
    return adjusted


def a12(a: np.ndarray, b: np.ndarray) -> float:
    """Vargha-Delaney A of ``a`` over ``b``: over every pair, P(X > Y) + 1/2 P(X = Y); NaN when
    a sample is empty."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.size == 0 or y.size == 0:
        return float("nan")
    diff = np.subtract.outer(x, y)
    return float(((diff > 0).sum() + 0.5 * (diff == 0).sum()) / diff.size)


def a12_magnitude(a: float) -> str:
    """negligible < 0.56 <= small < 0.64 <= medium < 0.71 <= large, on the A of the larger side
    (``max(A, 1 - A)``: A and 1 - A say the same with the methods swapped); ``n/a`` for NaN."""
    if math.isnan(a):
        return "n/a"
    larger = max(a, 1.0 - a)
    for bound, label in A12_BOUNDS:
        if larger < bound:
            return label
    return "large"


def sign_flip_test(differences: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """Two-sided sign-flip permutation test of a zero mean of independent paired differences
    (one per unit): (mean difference, p-value). Under the null each difference is as likely
    negated, so p is the share of sign patterns whose mean is at least as far from 0 as the
    observed one: every pattern up to :data:`EXACT_SIGN_FLIP_UNITS` units (the smallest p is
    then ``2 / 2**n``), a seeded sample of :data:`SIGN_FLIP_SAMPLES` beyond (p counted with
    the observed pattern, so never 0). NaN without units."""
    d = np.asarray(differences, dtype=np.float64)
    if d.size == 0:
        return float("nan"), float("nan")
    observed = float(d.mean())
    signs = _sign_patterns(d.size, seed if d.size > EXACT_SIGN_FLIP_UNITS else 0)
    extra = 0 if d.size <= EXACT_SIGN_FLIP_UNITS else 1
    means = signs @ d / d.size
    # a tolerance: the pattern of the observation must count as "at least as far"
    hits = np.count_nonzero(np.abs(means) >= abs(observed) - 1e-12)
    return observed, float((hits + extra) / (signs.shape[0] + extra))


@lru_cache(maxsize=16)
def _sign_patterns(n: int, seed: int) -> np.ndarray:
    """The sign patterns of :func:`sign_flip_test` for ``n`` units, made once per ``n`` (a
    comparison table tests hundreds of pairs over a few sample sizes): every pattern in
    ``itertools.product((1, -1), repeat=n)`` order (pattern ``i`` negates unit ``j`` where bit
    ``n - 1 - j`` of ``i`` is set), or the seeded sample. Read-only: it is shared."""
    if n <= EXACT_SIGN_FLIP_UNITS:
        bits = (np.arange(2**n)[:, None] >> np.arange(n - 1, -1, -1)) & 1
        signs = 1.0 - 2.0 * bits
    else:
        signs = np.random.default_rng(seed).choice((1.0, -1.0), size=(SIGN_FLIP_SAMPLES, n))
    signs.setflags(write=False)
    return signs


def wilson_interval(successes: int, trials: int) -> tuple[float | None, float | None]:
    """The 95 % Wilson score interval of a proportion; (None, None) without trials."""
    if trials <= 0:
        return None, None
    p = successes / trials
    z2 = _Z95**2
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = _Z95 * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials**2)) / (1 + z2 / trials)
    return max(0.0, centre - half), min(1.0, centre + half)
