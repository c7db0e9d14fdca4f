"""Pure functions over polars frames: windows, thresholds, detection, metrics, statistics.

Never imports :mod:`workbench.io`: the input is a long frame table (``FrameTable.with_identity()``
of many simulations, concatenated), the output polars tables. See ``docs/evaluation.md``.
"""

from __future__ import annotations

from workbench.evaluation.config import (
    DEFAULT_CONFIDENCES,
    DEFAULT_TTFS,
    PROTOCOLS,
    EvaluationConfig,
)
from workbench.evaluation.metrics import auc_pr, auc_roc, detection_metrics, metric_exprs
from workbench.evaluation.protocols import EvaluationResult, evaluate_frames
from workbench.evaluation.stats import cohens_d, compare_methods, mann_whitney
from workbench.evaluation.thresholds import (
    GammaThreshold,
    WindowAggregates,
    fit_gamma_threshold,
    threshold_for,
    window_aggregates,
)

__all__ = [
    "DEFAULT_CONFIDENCES",
    "DEFAULT_TTFS",
    "PROTOCOLS",
    "EvaluationConfig",
    "EvaluationResult",
    "GammaThreshold",
    "WindowAggregates",
    "auc_pr",
    "auc_roc",
    "cohens_d",
    "compare_methods",
    "detection_metrics",
    "evaluate_frames",
    "fit_gamma_threshold",
    "mann_whitney",
    "metric_exprs",
    "threshold_for",
    "window_aggregates",
]
