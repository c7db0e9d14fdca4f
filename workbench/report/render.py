"""Build the report from the result tables, in the order a reader needs it: the answer first
(which method predicts failures, against which reference, with what uncertainty and cost), then
the evidence (intervals, conditions, run timelines, fail-safe cost), then every full table,
collapsed. Rendered by :mod:`workbench.report.document` to one self-contained HTML file and a
Markdown twin; everything comes from the Parquet tables, so a report can be rebuilt without
rescoring.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from workbench.evaluation.protocols import (
    CORRECTED,
    DEFAULT_PROTOCOL,
    FAITHFUL,
    by_protocol,
    ordered,
)
from workbench.evaluation.references import REFERENCE_KIND
from workbench.report import figures, sections
from workbench.report import tables as rt
from workbench.report.answer import answer_section
from workbench.report.document import Block, Report, format_cell, to_html, to_markdown
from workbench.report.timelines import timeline_gallery

__all__ = ["Block", "Report", "build_report", "format_cell", "to_html", "to_markdown"]


def _overview(report: Report, summary: pl.DataFrame, run: dict[str, Any]) -> None:
    protocols = ordered(summary["protocol"].unique().to_list())
    methods = sorted(rt.with_method(summary)["method"].unique().to_list())
    config = run.get("config", {})
    confidences = ", ".join(f"{c:g}" for c in config.get("confidences", []))
    ttfs = ", ".join(f"{t:g}" for t in config.get("ttfs", []))
    report.p(
        f"Setting. Protocols: {', '.join(protocols)}. Methods: {', '.join(methods)}."
        f" Confidence levels: {confidences}; times to failure (s): {ttfs};"
        f" window aggregate: {config.get('aggregation', '?')}. "
        "Metrics in percent; benchmark rows pool the counts of their simulations (micro)."
        + (f" Run {run['run_id']} (run.json)." if run.get("run_id") else "")
    )


def _evidence_figures(
    report: Report, summary: pl.DataFrame, points: pl.DataFrame, run: dict[str, Any]
) -> None:
    """The forest plot of F3 with intervals (``points``: the headline points), then F3 against
    the confidence level."""
    drawn = run.get("bootstrap") or {}
    report.h2("F3 with 95 % intervals, and against the confidence level")
    if points.height:
        report.p(
            "Each method and reference over all benchmarks (micro, mean over TTF) at its"
            " headline level. Intervals: 95 % percentile cluster bootstrap"
            f" ({drawn.get('n', 'none')} replicates by {drawn.get('cluster_by', '-')}, seed"
            f" {drawn.get('seed', '-')}), nominal runs held fixed."
        )
        report.figure(
            figures.forest_figure(points),
            "forest",
            "F3 (%) with its 95 % cluster-bootstrap interval per method, one panel per"
            " protocol. Look at whether a method's interval lies right of the dashed"
            " always_anomalous line: only then does it predict failures rather than detect the"
            " condition.",
        )
    report.figure(
        figures.f3_confidence_figure(rt.f3_by_confidence(summary)),
        "f3_confidence",
        "F3 (%) over all benchmarks (micro, mean over TTF) per confidence level (Fig. 5 of the"
        " paper). Look at how fast F3 falls as the threshold rises: a flat curve means the"
        " level hardly matters, a peak means the choice of level is part of the result.",
    )


def _full_tables(
    report: Report,
    tables: dict[str, pl.DataFrame],
    best: pl.DataFrame,
    points: pl.DataFrame,
    comparisons: str,
    bench_scorers: pl.DataFrame | None,
) -> None:
    """Every table, each collapsed under its title (``points``: the headline points)."""
    summary = tables["summary"]
    report.h2("Full tables")
    report.p(
        "Each table collapsed under its title; every table of the evaluation is also in its"
        " results folder as Parquet. Metrics in percent, times in seconds."
    )
    if points.height:
        with report.details("Headline per protocol: F3, precision, recall, FPR with intervals"):
            report.p(
                "At the out-of-sample level (choice) where the evaluation has one, else the best"
                " in sample; ΔF3 vs reference: F3 minus always_anomalous's with its paired"
                " interval; failure_predictor: that interval lies above 0."
            )
            report.table(
                rt.headline_table(points, tables.get("margins"), tables.get("operating_points"))
            )
    with report.details("Table I: precision, recall and F3 per benchmark and time to failure"):
        report.p(
            "Each method at its best confidence level in sample (highest F3 over all"
            " benchmarks, mean over TTF); columns metric@TTF in seconds, in percent."
        )
        _references_note(report, summary)
        report.table(rt.table_one(summary))
    deltas = rt.protocol_deltas(summary)
    if deltas.height:
        with report.details("Corrected against faithful protocol"):
            report.p(
                "Recall and F3 (%) per method and benchmark, mean over simulations (macro), TTF"
                f" and confidence levels; Δ = {CORRECTED} - {FAITHFUL}."
            )
            report.table(deltas)
    if "conformance" in tables and tables["conformance"].height:
        with report.details("Conformance with the published results"):
            report.p(
                "Per model (every confidence level: confidence empty) and confidence level:"
                " thresholds against the published ones (relative error); published"
                " (simulation, TTF) rows whose detected, missed and undetectable counts all"
                " agree (exact), the largest difference of a row's recall; agreement of the"
                " per-failure outcomes (published as detected or missed; all: undetectable"
                " included)."
            )
            report.table(tables["conformance"])
    _comparisons(report, tables, best, comparisons)
    _threshold_free_and_alarms(report, tables, best)
    with report.details("Thresholds and their held-out false-alarm rates"):
        _thresholds(report, tables["thresholds"])
    if bench_scorers is not None and bench_scorers.height:
        with report.details("Scorer cost (workbench bench scorers)"):
            report.p(
                "From bench_scorers.parquet; ms per frame by batch size; x_dave2: the cost over"
                " one DAVE-2 pass at the same batch, at one machine speed."
            )
            report.table(bench_scorers)


def _threshold_free_and_alarms(
    report: Report, tables: dict[str, pl.DataFrame], best: pl.DataFrame
) -> None:
    """The AUC table and the runs-with-an-alarm table, each collapsed (when present)."""
    if "auc" in tables and tables["auc"].height:
        with report.details("Threshold-free metrics (window and frame AUCs)"):
            report.p(
                "Window level: detection windows of detectable failures against nominal"
                " windows; *_anomalous: against the eligible windows of the anomalous runs (no"
                " off-track frame, not within the guard before an onset); *_matched: against"
                " those whose condition intensity is within 0.05 of the positive window's."
                " frame_*: mean over simulations of the per-frame variant of the replication"
                " package."
            )
            report.table(rt.auc_table(tables["auc"]))
    if "alarms" in tables and tables["alarms"].height:
        with report.details("Runs with an alarm: failure-free, failing and nominal"):
            report.p(
                "Per method at its best confidence level: runs with at least one alarm window,"
                " and the median share (%) of a run's negative windows that alarm (failing"
                " runs: its eligible windows; failure-free and nominal runs: every window). A"
                " detector of the condition alarms in failure-free anomalous runs as often as"
                " in failing ones."
            )
            report.table(sections.alarmed_runs_table(tables["alarms"], best))


def _comparisons(
    report: Report, tables: dict[str, pl.DataFrame], best: pl.DataFrame, which: str
) -> None:
    full = tables.get("comparisons", pl.DataFrame())
    shown = rt.comparisons_table(full, best, which)
    with report.details(f"Comparisons between methods ({shown.height} rows)"):
        scope = (
            "every pair"
            if which == "all"
            else "the pairs of the paper's methods and each of them against always_anomalous"
            " (report --comparisons all for every pair; all of them in comparisons.parquet)"
        )
        report.p(
            f"Shown: {scope}. At the confidence level most methods do best at, over"
            " per-simulation F3 (mean over TTF): wilcoxon, the paired Wilcoxon signed-rank test"
            " (n = simulations); sign_flip, a sign-flip permutation test over condition"
            " families (n = families); mann_whitney only where the two methods are defined on"
            " different simulations. p Holm: Holm-adjusted within each (protocol, test,"
            " benchmark); significant: p Holm < 0.05; A12: Vargha-Delaney effect size."
            " Simulations without a detectable failure are left out."
        )
        if shown.height:
            report.table(shown)
        else:
            report.p("No pair to compare.")


def _thresholds(report: Report, thresholds: pl.DataFrame) -> None:
    report.p(
        "held-out FA: the share (%) of nominal windows above the threshold fitted without"
        " their run (each nominal run left out in turn), with its 95 % Wilson interval; empty"
        " where a benchmark is calibrated on a single run."
    )
    th = rt.with_method(thresholds)
    heldout = (
        [
            rt.interval_text(
                "heldout_false_alarm_rate", "heldout_ci_low", "heldout_ci_high", "held-out FA %"
            ),
            "heldout_windows",
        ]
        if "heldout_false_alarm_rate" in th.columns
        else []
    )
    shown = ["protocol", "method", "benchmark", "confidence", "threshold", "shape", "scale"]
    th = th.select(*shown, "n_windows", *heldout)
    report.table(th.sort(by_protocol("method", "benchmark", "confidence")))


def _references_note(report: Report, summary: pl.DataFrame) -> None:
    """What the reference rows of the tables are (when the summary holds any)."""
    if "kind" not in summary.columns or not (summary["kind"] == REFERENCE_KIND).any():
        return
    report.p(
        "Rows of kind reference are not methods but what knowing the condition achieves:"
        " always_anomalous alarms on every window of an anomalous run and never on a nominal"
        " one; condition_intensity alarms when the logged condition intensity is above 0;"
        " drift_cte thresholds |CTE|, the distance from the centre line, which is privileged"
        " (the simulator's ground truth, unknown to the car). A method predicts failures only"
        " where it beats them."
    )


def _condition_sections(
    report: Report, tables: dict[str, pl.DataFrame], best: pl.DataFrame, warmup_s: float = 0.0
) -> None:
    """Per condition, and the intensity at failures and first alarms of ramped runs (logs with
    a logged condition only)."""
    frames = tables["frames"]
    if "condition" not in frames.columns:
        return
    report.h2("Results per condition")
    report.p(
        "Anomalous runs grouped by their condition; each method at its best confidence level,"
        " the group's counts pooled (micro) and averaged over TTF; failures: onsets in the runs."
    )
    groups = sections.simulation_conditions(frames)
    report.table(sections.grouped_table(tables["summary"], groups, best, "condition"))
    rows = sections.intensity_rows(frames, tables["windows"], tables["thresholds"], best, warmup_s)
    if rows.height == 0:
        return
    report.h2("Intensity at the first failure and the first alarm (ramped runs)")
    report.p(
        f"Runs whose condition thickens during the run; protocol {DEFAULT_PROTOCOL}, each method"
        " at its best confidence level. The first alarm is the end of the first window at or"
        " above the threshold that starts after the warm-up (the first"
        f" {warmup_s:g} s of a run); lead: seconds from it to the first failure (negative:"
        " after). The median intensity at the first failure and the lead are over the runs"
        " with a failure (with_failure); at the first alarm over every run with an alarm"
        " (with_alarm), and apart over the failing (_failing) and failure-free"
        " (_failure_free) runs."
    )
    report.table(sections.intensity_table(rows))
    report.figure(
        figures.intensity_figure(rows),
        "intensity",
        "Condition intensity at the first alarm against that at the first failure, per ramped"
        " run and method (below the diagonal: warned before the failure)",
    )


def _failsafe_section(report: Report, failsafe: list[dict[str, Any]]) -> None:
    report.h2("Fail-safe studies")
    report.p(
        "One row per `workbench study failsafe` (its --json summary): failures without and with"
        " the fail-safe, nominal interventions, autonomy ratios, stranded runs, lead times, time"
        " to safe and the false-alarm rate on held-out nominal windows."
    )
    report.table(sections.failsafe_table(failsafe))
    _failsafe_cost(report, failsafe)


def _failsafe_cost(report: Report, failsafe: list[dict[str, Any]]) -> None:
    from workbench.report import failsafe_cost

    report.p(
        "What each study's fail-safe cost: the handover share of the failing and the"
        " failure-free anomalous runs (by the baseline's outcome), interventions and added trip"
        " time where there was nothing to prevent, and the uncapped time from the start of the"
        " alarm on at each failure's onset. A monitor is worth its cost only if it beats the"
        " condition and random triggers at equal handover share:"
    )
    report.table(failsafe_cost.cost_table(failsafe))
    for line in failsafe_cost.verdicts(failsafe) or ["no reference trigger among these studies"]:
        report.p(f"- {line}")
    report.figure(
        failsafe_cost.cost_figure(failsafe),
        "failsafe_cost",
        "Failures prevented against the handover share of failure-free anomalous driving, one"
        " point per study (trigger and confidence level); shaded: the goal",
    )


def build_report(
    tables: dict[str, pl.DataFrame],
    run: dict[str, Any],
    *,
    max_timelines: int = 24,
    bench_scorers: pl.DataFrame | None = None,
    failsafe: list[dict[str, Any]] | None = None,
    comparisons: str = "paper",
) -> Report:
    """The whole report from the result tables (``summary``, ``thresholds``, ``failures``,
    ``frames``; ``comparisons``, ``auc``, ``simulations``, ``conformance``, ``windows``,
    ``alarms``, ``margins``, ``operating_points`` when present) and the summaries of fail-safe
    studies (``study failsafe --json``). ``comparisons``: ``paper`` (the paper's methods and
    always_anomalous) or ``all`` pairs in the comparisons table."""
    summary = tables["summary"]
    report = Report(title=f"Failure prediction: {run.get('command', 'evaluation')}")
    # each method's headline level and figures, shared by the answer, the forest plot, the
    # gallery and the full tables
    points = rt.headline_points(summary, tables.get("operating_points"))
    answer_section(report, tables, run, bench_scorers, points)
    _overview(report, summary, run)
    _evidence_figures(report, summary, points, run)
    best = rt.best_confidence(summary)
    if "windows" in tables:
        warmup = run.get("warmup_s")
        _condition_sections(report, tables, best, warmup["seconds"] if warmup else 0.0)
    report.h2("Run timelines")
    report.p(
        "Per method at its headline level: the failing run it warned earliest of, the one it"
        " warned latest of or missed, and the failure-free anomalous run where it alarmed most."
    )
    timeline_gallery(report, tables, points, max_timelines)
    if failsafe:
        _failsafe_section(report, failsafe)
    _full_tables(report, tables, best, points, comparisons, bench_scorers)
    return report
