"""Pure functions over polars frames: windows, thresholds, detection, metrics, statistics.

Never imports :mod:`workbench.io`: the input is a long frame table (``FrameTable.with_identity()``
of many simulations, concatenated), the output polars tables. See ``docs/evaluation.md``; the
module map is in ``docs/extending.md`` ("Adding a protocol").
"""

from __future__ import annotations

from workbench.evaluation.calibration import (
    CalibratedThreshold,
    calibrated_threshold,
    fit_nominal_threshold,
    is_false_alarm,
    raises_alarm,
    threshold_for,
)
from workbench.evaluation.config import DEFAULT_CONFIDENCES, DEFAULT_TTFS, EvaluationConfig
from workbench.evaluation.evaluate import EvaluationResult, evaluate_frames
from workbench.evaluation.metrics import (
    METRICS,
    auc_pr,
    auc_roc,
    detection_metrics,
    metric_exprs,
    metric_names,
)
from workbench.evaluation.protocols import (
    DEFAULT_PROTOCOL,
    Protocol,
    get_protocol,
    protocol_names,
    resolve_protocols,
)
from workbench.evaluation.stats import (
    cohens_d,
    compare_methods,
    mann_whitney,
    wilcoxon_signed_rank,
)
from workbench.evaluation.thresholds import GammaThreshold, conformal_threshold, fit_gamma_threshold
from workbench.evaluation.windows import WindowAggregates, window_aggregates

__all__ = [
    "DEFAULT_CONFIDENCES",
    "DEFAULT_PROTOCOL",
    "DEFAULT_TTFS",
    "METRICS",
    "CalibratedThreshold",
    "EvaluationConfig",
    "EvaluationResult",
    "GammaThreshold",
    "Protocol",
    "WindowAggregates",
    "auc_pr",
    "auc_roc",
    "calibrated_threshold",
    "conformal_threshold",
    "cohens_d",
    "compare_methods",
    "detection_metrics",
    "evaluate_frames",
    "fit_gamma_threshold",
    "fit_nominal_threshold",
    "get_protocol",
    "is_false_alarm",
    "mann_whitney",
    "metric_exprs",
    "metric_names",
    "protocol_names",
    "raises_alarm",
    "resolve_protocols",
    "threshold_for",
    "wilcoxon_signed_rank",
    "window_aggregates",
]
