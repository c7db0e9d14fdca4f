"""One evaluation of a long frame table under one protocol (``shared/design/PROTOCOL.md``).

Input: the concatenated frame tables (:mod:`workbench.evaluation.frames`). Output
(:class:`EvaluationResult`): the tables ``frames``, ``windows``, ``thresholds``, ``failures``,
``summary``, ``auc``, ``simulations`` and ``comparisons`` (schemas in ``docs/evaluation.md``).
The protocol object is chosen once, from the configuration; every step that differs between
protocols asks it.
"""

from __future__ import annotations

from dataclasses import dataclass

import polars as pl

from workbench.evaluation.auc_uncertainty import ITEM_BUILDERS, with_auc_intervals
from workbench.evaluation.calibration import calibration_groups, fit_thresholds
from workbench.evaluation.config import EvaluationConfig
from workbench.evaluation.detection import failure_windows, score_failures
from workbench.evaluation.frames import prepare_frames, simulation_table
from workbench.evaluation.operating import (
    heldout_false_alarms,
    operating_points,
    with_heldout_rates,
)
from workbench.evaluation.protocols import get_protocol
from workbench.evaluation.stats import compare_methods
from workbench.evaluation.summary import summarise
from workbench.evaluation.threshold_free import threshold_free
from workbench.evaluation.uncertainty import (
    BootstrapConfig,
    reference_margins,
    replicate_summary,
    simulation_clusters,
    with_intervals,
)
from workbench.evaluation.windows import WINDOW_COLUMNS


@dataclass
class EvaluationResult:
    """Every table of one evaluation (see ``docs/evaluation.md`` for the columns)."""

    frames: pl.DataFrame
    windows: pl.DataFrame
    thresholds: pl.DataFrame
    failures: pl.DataFrame
    summary: pl.DataFrame
    auc: pl.DataFrame
    simulations: pl.DataFrame
    comparisons: pl.DataFrame
    config: EvaluationConfig
    margins: pl.DataFrame
    operating_points: pl.DataFrame

    TABLES = (
        "frames",
        "windows",
        "thresholds",
        "failures",
        "summary",
        "auc",
        "simulations",
        "comparisons",
        "margins",
        "operating_points",
    )

    def tables(self) -> dict[str, pl.DataFrame]:
        """Name -> table, in the order they are written."""
        return {name: getattr(self, name) for name in self.TABLES}


def evaluate_frames(
    frames: pl.DataFrame,
    config: EvaluationConfig | None = None,
    *,
    scorers: list[str] | None = None,
    compare: bool = True,
    bootstrap: BootstrapConfig | None = None,
) -> EvaluationResult:
    """Evaluate every scorer of a long frame table under one protocol.

    Args:
        frames: the concatenated frame tables (see :mod:`workbench.evaluation.frames`).
        config: protocol, confidence levels, times to failure, aggregation, calibration groups.
        scorers: restrict to these scorer labels (default: every ``score:<label>`` column).
        compare: compute the pairwise comparisons of the scorers.
        bootstrap: the cluster bootstrap of the intervals and margins (default: none; the
            interval columns are then null).

    Raises:
        CalibrationError: no nominal simulation for a benchmark, degenerate nominal scores, a
            simulation without scores of a scorer.
        SchemaError: missing columns, inconsistent identities.
    """
    config = config or EvaluationConfig()
    protocol = get_protocol(config.protocol)
    df, labels = prepare_frames(frames, scorers)
    sims = simulation_table(df, protocol.frame_rate(config))
    groups = calibration_groups(sims, config.calibration)
    windows = (
        protocol.windows(df, sims, labels, groups, config)
        .with_columns(pl.lit(config.protocol).alias("protocol"))
        .select(WINDOW_COLUMNS)
        .sort("scorer", "simulation", "window")
    )
    thresholds = fit_thresholds(windows, groups, labels, config)
    thresholds = with_heldout_rates(thresholds, heldout_false_alarms(windows, groups, config))
    fw = failure_windows(df, sims, protocol, config)
    failures = score_failures(df, fw, labels, thresholds, protocol, config)
    summary = summarise(failures, windows, thresholds, groups, sims, labels, protocol, config)
    auc = threshold_free(df, failures, windows, groups, sims, labels, protocol, config)
    bootstrap = bootstrap or BootstrapConfig(n=0)
    clusters = simulation_clusters(df, bootstrap.cluster_by)
    comparisons = compare_methods(
        summary if compare else summary.head(0),
        key="scorer",
        clusters=clusters,
        unit=bootstrap.cluster_by,
    )
    replicates = replicate_summary(summary, clusters, protocol, bootstrap)
    if bootstrap.n:
        items = pl.concat(
            [build(failures, windows, groups, config) for build in ITEM_BUILDERS.values()]
        )
        anomalous = sims.filter(pl.col("role") == "anomalous")["simulation"].sort().to_list()
        auc = with_auc_intervals(auc, items, anomalous, clusters, bootstrap)
    else:
        auc = with_auc_intervals(auc, pl.DataFrame(), [], clusters, bootstrap)
    return EvaluationResult(
        frames=df.drop("pos"),
        windows=windows,
        thresholds=thresholds,
        failures=failures,
        summary=with_intervals(summary, replicates),
        auc=auc,
        simulations=sims.with_columns(pl.lit(config.protocol).alias("protocol")),
        comparisons=comparisons,
        config=config,
        margins=reference_margins(summary, replicates),
        operating_points=operating_points(summary, clusters, protocol),
    )
