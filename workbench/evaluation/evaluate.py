"""One evaluation of a long frame table under one protocol (``shared/design/PROTOCOL.md``).

Input: the concatenated frame tables (:mod:`workbench.evaluation.frames`). Output
(:class:`EvaluationResult`): the tables ``frames``, ``windows``, ``thresholds``, ``failures``,
``summary``, ``auc``, ``simulations``, ``comparisons`` and ``alarms`` (schemas in
``docs/evaluation.md``); the reference methods (:mod:`workbench.evaluation.references`) asked
for are evaluated as scorers, and ``summary``, ``auc``, ``comparisons`` and ``alarms`` say in
``kind`` whether a row is a method's or a reference's.
The protocol object is chosen once, from the configuration; every step that differs between
protocols asks it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import polars as pl

from workbench.evaluation import references as refs
from workbench.evaluation.alarms import (
    alarm_table,
    anomalous_windows,
    exclude_warmup_failures,
    exclude_warmup_windows,
)
from workbench.evaluation.auc_uncertainty import auc_items, with_auc_intervals
from workbench.evaluation.calibration import (
    THRESHOLD_SCHEMA,
    calibration_groups,
    fit_thresholds,
)
from workbench.evaluation.config import EvaluationConfig
from workbench.evaluation.detection import failure_windows, score_failures
from workbench.evaluation.frames import prepare_frames, simulation_table
from workbench.evaluation.hard_negatives import anomalous_negative_aucs
from workbench.evaluation.inputs import EvaluationInputs
from workbench.evaluation.operating import (
    heldout_false_alarms,
    operating_points,
    with_heldout_rates,
)
from workbench.evaluation.protocols import get_protocol
from workbench.evaluation.stats import compare_methods
from workbench.evaluation.summary import summarise
from workbench.evaluation.threshold_free import (
    AUC_SCHEMA,
    threshold_free,
    with_pooled_benchmark,
)
from workbench.evaluation.uncertainty import (
    BootstrapConfig,
    reference_margins,
    replicate_summary,
    simulation_clusters,
    with_intervals,
)
from workbench.evaluation.windows import WINDOW_COLUMNS

if TYPE_CHECKING:
    pass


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
    alarms: pl.DataFrame
    config: EvaluationConfig
    margins: pl.DataFrame
    operating_points: pl.DataFrame
    references: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    TABLES = (
        "frames",
        "windows",
        "thresholds",
        "failures",
        "summary",
        "auc",
        "simulations",
        "comparisons",
        "alarms",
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
    references: Sequence[str] = (),
    bootstrap: BootstrapConfig | None = None,
) -> EvaluationResult:
    """Evaluate every scorer of a long frame table under one protocol.

    Args:
        frames: the concatenated frame tables (see :mod:`workbench.evaluation.frames`).
        config: protocol, confidence levels, times to failure, aggregation, calibration groups.
        scorers: restrict to these scorer labels (default: every ``score:<label>`` column).
        compare: compute the pairwise comparisons of the scorers.
        references: reference methods to evaluate beside the scorers
            (:data:`~workbench.evaluation.references.REFERENCE_NAMES`); one the frame table
            cannot give is left out, said in ``notes``.
        bootstrap: the cluster bootstrap of intervals and margins (default none: null ones).

    Raises:
        CalibrationError: no nominal simulation for a benchmark, degenerate nominal scores, a
            simulation without scores of a scorer.
        SchemaError: missing columns, inconsistent identities, a scorer named as a reference.
    """
    config = config or EvaluationConfig()
    protocol = get_protocol(config.protocol)
    frames, added, notes = refs.add_references(frames, references)
    df, labels = prepare_frames(frames, None if scorers is None else [*scorers, *added])
    sims = simulation_table(df, protocol.frame_rate(config))
    groups = calibration_groups(sims, config.calibration)
    every_window = (
        protocol.windows(df, sims, labels, groups, config)
        .with_columns(pl.lit(config.protocol).alias("protocol"))
        .select(WINDOW_COLUMNS)
        .sort("scorer", "simulation", "window")
    )
    # the alarms table counts the warm-up's alarms apart even when the counts leave it out
    windows = every_window
    if config.exclude_warmup:
        windows = exclude_warmup_windows(every_window, sims, config).sort(
            "scorer", "simulation", "window"
        )
    thresholds = _thresholds(windows, groups, labels, config)
    fw = failure_windows(df, sims, protocol, config)
    if config.exclude_warmup:
        fw = exclude_warmup_failures(fw, sims, config)
    failures = score_failures(df, fw, labels, thresholds, protocol, config)
    inputs = EvaluationInputs(df, sims, groups, labels, protocol, config)
    summary = summarise(inputs, failures=failures, windows=windows, thresholds=thresholds)
    anomalous = anomalous_windows(df, sims, labels, config)
    bootstrap = bootstrap or BootstrapConfig(n=0)
    clusters = simulation_clusters(df, bootstrap.cluster_by)
    comparisons = compare_methods(
        summary if compare else summary.head(0),
        key="scorer",
        clusters=clusters,
        unit=bootstrap.cluster_by,
    )
    replicates = replicate_summary(summary, clusters, protocol, bootstrap)
    auc = _aucs(inputs, failures, windows, anomalous, clusters, bootstrap)
    return EvaluationResult(
        frames=df.drop("pos"),
        windows=windows,
        thresholds=thresholds,
        failures=failures,
        summary=with_intervals(summary, replicates),
        auc=refs.with_kind(auc),
        simulations=sims.with_columns(pl.lit(config.protocol).alias("protocol")),
        comparisons=comparison_kind(comparisons),
        alarms=alarm_table(every_window, anomalous, df, thresholds, sims, groups, config),
        config=config,
        references=added,
        notes=notes,
        margins=refs.with_kind(reference_margins(summary, replicates)),
        operating_points=refs.with_kind(operating_points(summary, clusters, protocol)),
    )


def _thresholds(
    windows: pl.DataFrame, groups: pl.DataFrame, labels: list[str], config: EvaluationConfig
) -> pl.DataFrame:
    """Gamma fits for the scorers, the rule of each rule reference
    (:data:`~workbench.evaluation.references.RULE_THRESHOLDS`), each with its held-out
    nominal false-alarm rate."""
    fitted = [s for s in labels if s not in refs.RULE_THRESHOLDS]
    rules = refs.rule_thresholds(
        groups, windows, labels, config.protocol, config.confidences, config.aggregation
    )
    thresholds = pl.concat(
        [fit_thresholds(windows, groups, fitted, config), rules.select(list(THRESHOLD_SCHEMA))]
    )
    heldout = heldout_false_alarms(windows, groups, config, rules=refs.RULE_THRESHOLDS)
    return with_heldout_rates(thresholds, heldout)


def _aucs(
    inputs: EvaluationInputs,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    anomalous: pl.DataFrame,
    clusters: pl.DataFrame,
    bootstrap: BootstrapConfig,
) -> pl.DataFrame:
    """The ``auc`` table with its intervals; with several benchmarks, the window levels pool
    them too (benchmark ``all``: :func:`.threshold_free.with_pooled_benchmark`)."""
    failures, anomalous, groups = with_pooled_benchmark(failures, anomalous, inputs.groups)
    inputs = replace(inputs, groups=groups)
    auc = _auc_table(inputs, failures, windows, anomalous)
    return _with_auc_intervals(inputs, auc, failures, windows, anomalous, clusters, bootstrap)


def _auc_table(
    inputs: EvaluationInputs,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    anomalous: pl.DataFrame,
) -> pl.DataFrame:
    """The threshold-free rows: nominal negatives (``threshold_free``), then anomalous and
    intensity-matched ones (:mod:`workbench.evaluation.hard_negatives`)."""
    config = inputs.config
    hard = pl.DataFrame(
        anomalous_negative_aucs(inputs.frames, failures, anomalous, config), schema=AUC_SCHEMA
    )
    return pl.concat(
        [
            threshold_free(inputs, failures=failures, windows=windows),
            hard.with_columns(pl.lit(config.protocol).alias("protocol")),
        ]
    )


def _with_auc_intervals(
    inputs: EvaluationInputs,
    auc: pl.DataFrame,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    anomalous: pl.DataFrame,
    clusters: pl.DataFrame,
    bootstrap: BootstrapConfig,
) -> pl.DataFrame:
    """``auc`` with the cluster-bootstrap intervals of its pooled rows
    (:func:`~workbench.evaluation.auc_uncertainty.with_auc_intervals`)."""
    df, sims, config = inputs.frames, inputs.sims, inputs.config
    items = (
        auc_items(df, failures, windows, anomalous, inputs.groups, config) if bootstrap.n else None
    )
    drawn = sims.filter(pl.col("role") == "anomalous")["simulation"].sort().to_list()
    return with_auc_intervals(auc, items, drawn, clusters, bootstrap)


def comparison_kind(comparisons: pl.DataFrame) -> pl.DataFrame:
    """``comparisons`` with ``kind``: ``"reference"`` when either method of the pair is a
    reference, ``"method"`` otherwise."""
    either = refs.is_reference("method_a") | refs.is_reference("method_b")
    kind = pl.when(either).then(pl.lit(refs.REFERENCE_KIND)).otherwise(pl.lit(refs.METHOD_KIND))
    return comparisons.with_columns(kind.alias("kind"))
