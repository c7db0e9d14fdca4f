"""Detection metrics from counts (precision, recall, F3, FPR) and threshold-free AUCs.

Counts follow the paper: TP = detected failures, FN = missed (detectable) failures, FP / TN =
windows without a failure that do / do not raise an alarm. A metric is *defined* when its
denominator is positive; recall and F3 need a detectable failure (TP + FN > 0). How an
undefined ratio is written is the protocol's choice (``Protocol.metric_value``):
:func:`defined_ratio` (null; the corrected protocol) or :func:`package_ratio` (every ratio 0
when TP is 0, the replication package's convention, kept by the faithful protocol).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import polars as pl


@dataclass(frozen=True)
class Counts:
    """The count columns a metric is a ratio of (polars expressions)."""

    tp: pl.Expr
    fn: pl.Expr
    fp: pl.Expr
    tn: pl.Expr


# Every metric computed from the counts: name -> (numerator, denominator), or (numerator,
# denominator, defined) when "defined" is more than a positive denominator. The summary table
# gets one column per entry, in this order, at every level (per simulation, micro, macro and the
# mean over TTF); adding a metric is adding an entry here (docs/extending.md).
METRICS: dict[str, Callable[[Counts], tuple[pl.Expr, ...]]] = {
    "precision": lambda c: (c.tp, c.tp + c.fp),
    "recall": lambda c: (c.tp, c.tp + c.fn),
    # F-beta with beta = 3: recall weighted 9 times precision; no failure, no F3
    "f3": lambda c: (c.tp, c.tp + 0.1 * c.fp + 0.9 * c.fn, (c.tp + c.fn) > 0),
    "fpr": lambda c: (c.fp, c.fp + c.tn),
}

# num, den, tp, defined -> the metric's value
Convention = Callable[[pl.Expr, pl.Expr, pl.Expr, pl.Expr], pl.Expr]
DEFINED_PREFIX = "defined:"


def defined_ratio(num: pl.Expr, den: pl.Expr, tp: pl.Expr, defined: pl.Expr) -> pl.Expr:
    """``num / den`` where the metric is defined, null elsewhere."""
    return pl.when(defined).then(num.cast(pl.Float64) / den.cast(pl.Float64))


def package_ratio(num: pl.Expr, den: pl.Expr, tp: pl.Expr, defined: pl.Expr) -> pl.Expr:
    """``num / den`` when TP > 0, else 0 (the replication package's convention)."""
    return pl.when(tp > 0).then(num.cast(pl.Float64) / den.cast(pl.Float64)).otherwise(0.0)


def metric_names() -> tuple[str, ...]:
    """The names of :data:`METRICS`, in order (read when a table is built)."""
    return tuple(METRICS)


def _parts(name: str, counts: Counts) -> tuple[pl.Expr, pl.Expr, pl.Expr]:
    num, den, *defined = METRICS[name](counts)
    return num, den, defined[0] if defined else den > 0


def _counts(tp: str, fn: str, fp: str, tn: str) -> Counts:
    return Counts(pl.col(tp), pl.col(fn), pl.col(fp), pl.col(tn))


def metric_exprs(
    tp: str = "tp",
    fn: str = "fn",
    fp: str = "fp",
    tn: str = "tn",
    *,
    convention: Convention = defined_ratio,
) -> list[pl.Expr]:
    """Polars expressions for every metric of :data:`METRICS` (``precision``, ``recall``,
    ``f3``, ``fpr``) from count columns, undefined ratios written by ``convention``.

    ``F3 = TP / (TP + 0.1 FP + 0.9 FN)`` (F-beta with beta = 3, recall weighted 9 times precision).
    """
    counts = _counts(tp, fn, fp, tn)
    exprs = []
    for name in METRICS:
        num, den, defined = _parts(name, counts)
        exprs.append(convention(num, den, counts.tp, defined).alias(name))
    return exprs


def defined_exprs(tp: str = "tp", fn: str = "fn", fp: str = "fp", tn: str = "tn") -> list[pl.Expr]:
    """Whether each metric of :data:`METRICS` is defined, as columns ``defined:<name>``."""
    counts = _counts(tp, fn, fp, tn)
    return [_parts(name, counts)[2].alias(DEFINED_PREFIX + name) for name in METRICS]


def detection_metrics(
    tp: int, fn: int, fp: int, tn: int, *, convention: Convention = defined_ratio
) -> dict[str, float | None]:
    """The same metrics for one set of counts (plain Python, for tests and notebooks); None
    where a metric is undefined under ``convention``."""
    row = pl.DataFrame({"tp": [tp], "fn": [fn], "fp": [fp], "tn": [tn]}).select(
        metric_exprs(convention=convention)
    )
    return {k: (None if v[0] is None else float(v[0])) for k, v in row.to_dict().items()}


def _scored(scores: np.ndarray) -> np.ndarray:
    """The scores as float64 (auc_pr ranks by negated scores: unsigned ones would wrap), NaN
    (not scored) left out."""
    values = np.asarray(scores, dtype=np.float64)
    return values[~np.isnan(values)]


def auc_roc(positives: np.ndarray, negatives: np.ndarray) -> float:
    """Area under the ROC curve: P(score of a positive > score of a negative), ties count 1/2.

    Args:
        positives: ``(p,)`` scores of positive items (higher = more uncertain).
        negatives: ``(q,)`` scores of negative items.

    Returns:
        The AUC in [0, 1]; NaN when either side is empty.
    """
    from scipy.stats import rankdata

    pos, neg = _scored(positives), _scored(negatives)
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    ranks = rankdata(np.concatenate([pos, neg]))
    u = ranks[: pos.size].sum() - pos.size * (pos.size + 1) / 2.0
    return float(u / (pos.size * neg.size))


def auc_pr(positives: np.ndarray, negatives: np.ndarray) -> float:
    """Area under the precision-recall curve by the trapezoidal rule over every distinct
    threshold, with the end point (recall 0, precision 1): what the replication package computes
    with scikit-learn's ``precision_recall_curve`` and ``auc``.

    Returns:
        The area in [0, 1]; NaN when there is no positive or no negative.
    """
    pos, neg = _scored(positives), _scored(negatives)
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    scores = np.concatenate([pos, neg])
    labels = np.concatenate([np.ones(pos.size), np.zeros(neg.size)])
    # any sort kind: tied scores are merged into one threshold below
    order = np.argsort(-scores, kind="mergesort")  # pragma: no mutate
    scores, labels = scores[order], labels[order]
    last_of_value = np.flatnonzero(np.append(np.diff(scores) != 0, True))
    tp = np.cumsum(labels)[last_of_value]
    fp = (last_of_value + 1) - tp
    precision = tp / (tp + fp)
    recall = tp / pos.size
    # scikit-learn stops at full recall and appends (recall 0, precision 1)
    stop = int(np.searchsorted(tp, pos.size)) + 1
    precision = np.concatenate([[1.0], precision[:stop]])
    recall = np.concatenate([[0.0], recall[:stop]])
    return float(np.trapezoid(precision, recall))


def ranked_aucs(scores: np.ndarray, positives: np.ndarray) -> list[tuple[float, float]]:
    """(AUC-ROC, AUC-PR) of one set of scores under each labelling in ``positives`` (``(m, n)``
    bool, a row per labelling), the scores sorted once: the same values as :func:`auc_roc` and
    :func:`auc_pr` of each row's positives against its negatives (the per-frame AUCs label the
    frames of a run once per TTF). NaN scores are left out; NaN where a row has no positive or
    no negative among the rest.
    """
    values = np.asarray(scores, dtype=np.float64)
    scored = ~np.isnan(values)
    values = values[scored]
    rows = np.asarray(positives, dtype=bool)[:, scored]
    order = np.argsort(-values, kind="mergesort")
    last_of_value = np.flatnonzero(np.append(np.diff(values[order]) != 0, True))
    if values.size == 0:
        return [(float("nan"), float("nan"))] * rows.shape[0]
    # true positives above each distinct score, every labelling at once
    tps = np.cumsum(rows[:, order], axis=1, dtype=np.int64)[:, last_of_value]
    fps = (last_of_value + 1) - tps
    tp_tied, fp_tied = np.diff(tps, prepend=0, axis=1), np.diff(fps, prepend=0, axis=1)
    # each negative beats no positive above its value and ties with those of its value; the
    # terms are halves of integers, so their sum is exact in any order
    wins = np.sum(fp_tied * ((tps - tp_tied) + tp_tied / 2.0), axis=1)
    out = []
    for tp, fp, u in zip(tps, fps, wins, strict=True):
        p = int(tp[-1])
        q = values.size - p
        if p == 0 or q == 0:
            out.append((float("nan"), float("nan")))
            continue
        # the curve up to full recall: the same values as over every point, then cut
        stop = int(np.searchsorted(tp, p)) + 1
        tp, fp = tp[:stop], fp[:stop]
        precision = np.concatenate([[1.0], tp / (tp + fp)])
        recall = np.concatenate([[0.0], tp / p])
        out.append((float(u) / (p * q), float(np.trapezoid(precision, recall))))
    return out
