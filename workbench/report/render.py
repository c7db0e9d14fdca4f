"""Build the report from the result tables: one document model rendered to HTML and Markdown.

The HTML is self-contained (PNG figures embedded as base64); the Markdown twin links the same
PNGs, written beside it. Everything comes from the Parquet tables, so a report can be rebuilt
without rescoring.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from typing import Any

import numpy as np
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


@dataclass
class Block:
    kind: str  # "h2" | "p" | "table" | "figure"
    text: str = ""
    table: pl.DataFrame | None = None
    png: bytes = b""
    name: str = ""


@dataclass
class Report:
    title: str
    blocks: list[Block] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def h2(self, text: str) -> None:
        self.blocks.append(Block("h2", text))

    def p(self, text: str) -> None:
        self.blocks.append(Block("p", text))

    def table(self, df: pl.DataFrame) -> None:
        self.blocks.append(Block("table", table=df))

    def figure(self, png: bytes, name: str, caption: str) -> None:
        self.blocks.append(Block("figure", text=caption, png=png, name=name))

    def figures(self) -> dict[str, bytes]:
        return {b.name: b.png for b in self.blocks if b.kind == "figure"}


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if np.isnan(value):
            return "n/a"
        # Six significant digits: confidence levels such as 0.99999 must not print as "1"
        # (the tables round their own metrics before they get here).
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.6g}"
    if isinstance(value, list):
        return ", ".join(map(str, value))
    return str(value)


def to_markdown(report: Report, figure_dir: str) -> str:
    """The Markdown twin; figures are linked as ``<figure_dir>/<name>.png``."""
    lines = [f"# {report.title}", ""]
    for block in report.blocks:
        if block.kind == "h2":
            lines += [f"## {block.text}", ""]
        elif block.kind == "p":
            lines += [block.text, ""]
        elif block.kind == "figure":
            lines += [f"![{block.text}]({figure_dir}/{block.name}.png)", "", f"*{block.text}*", ""]
        elif block.kind == "table" and block.table is not None:
            df = block.table
            if df.height == 0:
                lines += ["(no rows)", ""]
                continue
            lines.append("| " + " | ".join(df.columns) + " |")
            lines.append("|" + "|".join("---" for _ in df.columns) + "|")
            for row in df.iter_rows():
                lines.append("| " + " | ".join(_fmt(v).replace("|", "\\|") for v in row) + " |")
            lines.append("")
    return "\n".join(lines)


_CSS = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:12px;margin:0.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f0f0f0}
td:first-child,th:first-child{text-align:left}img{max-width:100%}figcaption{font-size:12px;color:#555}
h2{border-bottom:1px solid #ddd;padding-bottom:0.2em;margin-top:1.6em}
"""


def to_html(report: Report) -> str:
    """Self-contained HTML: styles inline, figures as base64 PNG."""
    out = [
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>{html.escape(report.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(report.title)}</h1>",
    ]
    for block in report.blocks:
        if block.kind == "h2":
            out.append(f"<h2>{html.escape(block.text)}</h2>")
        elif block.kind == "p":
            out.append(f"<p>{html.escape(block.text)}</p>")
        elif block.kind == "figure":
            data = base64.b64encode(block.png).decode("ascii")
            out.append(
                f"<figure><img alt='{html.escape(block.text)}'"
                f" src='data:image/png;base64,{data}'>"
                f"<figcaption>{html.escape(block.text)}</figcaption></figure>"
            )
        elif block.kind == "table" and block.table is not None:
            df = block.table
            if df.height == 0:
                out.append("<p>(no rows)</p>")
                continue
            head = "".join(f"<th>{html.escape(c)}</th>" for c in df.columns)
            body = "".join(
                "<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in row) + "</tr>"
                for row in df.iter_rows()
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
    out.append("</body></html>")
    return "\n".join(out)


def _timeline_protocol(failures: pl.DataFrame) -> str:
    """The protocol the timelines show: the default one when the tables hold it."""
    present = failures["protocol"].unique().to_list()
    return DEFAULT_PROTOCOL if DEFAULT_PROTOCOL in present else failures["protocol"][0]


def _pick_timelines(candidates: pl.DataFrame, max_timelines: int) -> list[dict[str, Any]]:
    """Spread the cap over simulations first: one method per simulation (the methods in turn),
    then a second method of every simulation, and so on; the picks in (simulation, method)
    order."""
    methods = candidates["method"].unique().sort().to_list()
    per_simulation = []
    for i, sim in enumerate(candidates["simulation"].unique().sort().to_list()):
        rows = candidates.filter(pl.col("simulation") == sim).rows(named=True)
        # simulation i starts with method i (mod the methods), then the ones after it
        per_simulation.append(
            sorted(rows, key=lambda r: (methods.index(r["method"]) - i) % len(methods))
        )
    picked: list[dict[str, Any]] = []
    for turn in range(max(map(len, per_simulation), default=0)):
        for rows in per_simulation:
            if turn < len(rows) and len(picked) < max_timelines:
                picked.append(rows[turn])
    return sorted(picked, key=lambda r: (r["simulation"], methods.index(r["method"])))


def _fps_of(sims: pl.DataFrame, protocol: str) -> dict[tuple[str | None, str], float]:
    """(method or None, simulation) -> the protocol's fps of the simulation."""
    fps_of: dict[tuple[str | None, str], float] = {}
    if sims.height:
        keyed = rt.with_method(sims) if "model" in sims.columns else sims
        for r in keyed.filter(pl.col("protocol") == protocol).iter_rows(named=True):
            fps_of[(r.get("method"), r["simulation"])] = r["fps"]
            fps_of[(None, r["simulation"])] = r["fps"]
    return fps_of


def _same_confidence(confidence: float) -> pl.Expr:
    return (pl.col("confidence") - confidence).abs() < 1e-12


def _timeline_png(
    row: dict[str, Any],
    frames: pl.DataFrame,
    failures: pl.DataFrame,
    thresholds: pl.DataFrame,
    protocol: str,
    fps: float,
) -> bytes | None:
    """The timeline figure of one (simulation, method), or None without its scores."""
    method, scorer, sim, confidence = (
        row[k] for k in ("method", "scorer", "simulation", "confidence")
    )
    f = frames.filter(pl.col("simulation") == sim)
    if "method" in f.columns:
        f = f.filter(pl.col("method") == method)
    column = f"score:{scorer}"
    if column not in f.columns or f.height == 0:
        return None
    mine = (
        (pl.col("protocol") == protocol)
        & (pl.col("method") == method)
        & _same_confidence(confidence)
    )
    th = thresholds.filter(
        mine & (pl.col("scorer") == scorer) & (pl.col("benchmark") == row["benchmark"])
    )
    fl = failures.filter(mine & (pl.col("simulation") == sim))
    counts = fl.group_by("outcome").len().sort("outcome")
    summary = ", ".join(f"{o}: {n}" for o, n in counts.iter_rows())
    return figures.timeline_figure(
        f["t_ns"].to_numpy() / 1e9,
        f[column].fill_null(np.nan).to_numpy(),
        f["off_track"].to_numpy(),
        float(th["threshold"][0]) if th.height else float("nan"),
        fl,
        float(fps),
        f"{sim} — {method} (confidence {confidence:g}, protocol {protocol}); {summary}",
    )


def _timelines(
    report: Report,
    frames: pl.DataFrame,
    failures: pl.DataFrame,
    thresholds: pl.DataFrame,
    best: pl.DataFrame,
    sims: pl.DataFrame,
    max_timelines: int,
) -> None:
    frames = rt.with_method(frames) if "model" in frames.columns else frames
    failures = rt.with_method(failures)
    thresholds = rt.with_method(thresholds)
    protocol = _timeline_protocol(failures)
    candidates = (
        failures.filter(pl.col("protocol") == protocol)
        .select("method", "scorer", "simulation", "benchmark")
        .unique()
        .join(
            best.filter(pl.col("protocol") == protocol).select("method", "confidence"), on="method"
        )
        .sort("simulation", "method")
    )
    total = candidates.height
    if total == 0:
        report.p("No anomalous simulation with failures to draw.")
        return
    picked = _pick_timelines(candidates, max_timelines)
    if len(picked) < total:
        message = (
            f"Showing {len(picked)} of {total} timelines (simulation x method): one method of"
            " every simulation first, then more; raise --max-timelines for more."
        )
        report.p(message)
        report.notes.append(message)
    fps_of = _fps_of(sims, protocol)
    for k, row in enumerate(picked):
        fps = (
            fps_of.get((row["method"], row["simulation"]))
            or fps_of.get((None, row["simulation"]))
            or 1.0
        )
        png = _timeline_png(row, frames, failures, thresholds, protocol, fps)
        if png is None:
            continue
        report.figure(
            png,
            f"timeline_{k:03d}",
            f"{row['simulation']}, {row['method']}: score, threshold, onsets (red) and detection"
            " windows per TTF (bars, bottom up)",
        )


def _overview(report: Report, summary: pl.DataFrame, run: dict[str, Any]) -> None:
    protocols = ordered(summary["protocol"].unique().to_list())
    methods = sorted(rt.with_method(summary)["method"].unique().to_list())
    config = run.get("config", {})
    confidences = ", ".join(f"{c:g}" for c in config.get("confidences", []))
    ttfs = ", ".join(f"{t:g}" for t in config.get("ttfs", []))
    report.p(
        f"Protocols: {', '.join(protocols)}. Methods: {', '.join(methods)}. Confidence levels: "
        f"{confidences}; times to failure (s): {ttfs};"
        f" window aggregate: {config.get('aggregation', '?')}. "
        "Metrics in percent; benchmark rows pool the counts of their simulations (micro)."
        + (f" Run {run['run_id']} (run.json)." if run.get("run_id") else "")
    )


def _headline_section(report: Report, tables: dict[str, pl.DataFrame], run: dict[str, Any]) -> None:
    """The forest plot (the first figure) and the headline table with every interval."""
    operating = tables.get("operating_points")
    points = rt.headline_points(tables["summary"], operating)
    if points.height == 0:
        return
    drawn = run.get("bootstrap") or {}
    report.h2("Headline: F3 with 95 % intervals")
    report.p(
        "Each method over all benchmarks (micro, mean over TTF) at the confidence level chosen"
        " out of sample (leave one condition family out; the level most folds chose) where the"
        " evaluation has one, else at its best level in sample (choice). Intervals: 95 %"
        f" percentile cluster bootstrap ({drawn.get('n', '?')} replicates by"
        f" {drawn.get('cluster_by', '?')}, seed {drawn.get('seed', '?')}), nominal runs held"
        " fixed. ΔF3 vs reference: F3 minus always_anomalous's with its paired interval; a"
        " failure predictor is a method whose interval lies above 0."
    )
    report.figure(
        figures.forest_figure(points),
        "forest",
        "F3 with its 95 % cluster-bootstrap interval per method (dashed: always_anomalous)",
    )
    report.table(rt.headline_table(points, tables.get("margins"), operating))


def _metric_sections(report: Report, tables: dict[str, pl.DataFrame], best: pl.DataFrame) -> None:
    """Table I, Fig. 5, the protocol deltas, conformance, comparisons and AUCs."""
    summary = tables["summary"]
    report.h2("Table I: precision, recall and F3 per benchmark and time to failure")
    report.p(
        "Each method at its best confidence level (highest F3 over all benchmarks, mean over TTF)."
    )
    _references_note(report, summary)
    report.table(rt.table_one(summary))
    report.h2("F3 against the confidence level (Fig. 5)")
    report.figure(
        figures.f3_confidence_figure(rt.f3_by_confidence(summary)),
        "f3_confidence",
        "F3 over all benchmarks (micro, mean over TTF) per confidence level",
    )
    deltas = rt.protocol_deltas(summary)
    if deltas.height:
        report.h2("Corrected against faithful protocol")
        report.p(
            "Recall and F3 per method and benchmark, mean over simulations (macro), TTF and"
            f" confidence levels; Δ = {CORRECTED} - {FAITHFUL}."
        )
        report.table(deltas)
    if "conformance" in tables and tables["conformance"].height:
        report.h2("Conformance with the published results")
        report.p(
            "Per model (every confidence level: confidence empty) and confidence level:"
            " thresholds against the published ones (relative error); published (simulation,"
            " TTF) rows whose detected, missed and undetectable counts all agree (exact), the"
            " largest difference of a row's recall; agreement of the per-failure outcomes"
            " (published as detected or missed; all: undetectable included)."
        )
        report.table(tables["conformance"])
    report.h2("Comparisons between methods (per-simulation F3, Vargha-Delaney A12)")
    report.p(
        "At the confidence level most methods do best at, over per-simulation F3 (mean over"
        " TTF): wilcoxon, the paired Wilcoxon signed-rank test (n = simulations); sign_flip, a"
        " sign-flip permutation test over condition families (n = families); mann_whitney only"
        " where the two methods are defined on different simulations. p Holm: Holm-adjusted"
        " within each (protocol, test, benchmark); significant: p Holm < 0.05. Simulations"
        " without a detectable failure are left out."
    )
    comparisons = rt.comparisons_table(tables.get("comparisons", pl.DataFrame()), best)
    if comparisons.height:
        report.table(comparisons)
    else:
        report.p("Only one method: nothing to compare.")
    if "auc" in tables and tables["auc"].height:
        report.h2("Threshold-free metrics")
        report.p(
            "Window level: detection windows of detectable failures against nominal windows;"
            " *_anomalous: against the eligible windows of the anomalous runs (no off-track"
            " frame, not within the guard before an onset); *_matched: against those whose"
            " condition intensity is within 0.05 of the positive window's (matched pairs)."
            " frame_*: mean over simulations of the per-frame variant of the replication"
            " package."
        )
        report.table(rt.auc_table(tables["auc"]))
    if "alarms" in tables and tables["alarms"].height:
        report.h2("Failure-free anomalous runs with an alarm")
        report.p(
            "Per method at its best confidence level: runs with at least one alarm window, and"
            " the median share of a run's negative windows that alarm (failing runs: its"
            " eligible windows; failure-free and nominal runs: every window). A detector of the"
            " condition alarms in failure-free anomalous runs as often as in failing ones."
        )
        report.table(sections.alarmed_runs_table(tables["alarms"], best))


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


def build_report(
    tables: dict[str, pl.DataFrame],
    run: dict[str, Any],
    *,
    max_timelines: int = 24,
    bench_scorers: pl.DataFrame | None = None,
    failsafe: list[dict[str, Any]] | None = None,
) -> Report:
    """The whole report from the result tables (``summary``, ``thresholds``, ``failures``,
    ``frames``, ``comparisons``; ``auc``, ``simulations``, ``conformance``, ``windows`` when
    present) and the summaries of fail-safe studies (``study failsafe --json``)."""
    summary = tables["summary"]
    report = Report(title=f"Failure prediction: {run.get('command', 'evaluation')}")
    _overview(report, summary, run)
    _headline_section(report, tables, run)
    best = rt.best_confidence(summary)
    _metric_sections(report, tables, best)
    if "windows" in tables:
        warmup = run.get("warmup_s")
        _condition_sections(report, tables, best, warmup["seconds"] if warmup else 0.0)
    if failsafe:
        _failsafe_section(report, failsafe)
    if bench_scorers is not None and bench_scorers.height:
        report.h2("Scorer cost")
        report.p(
            "From bench_scorers.parquet (workbench bench scorers); x_dave2: the cost over one "
            "DAVE-2 pass at the same batch, at one machine speed."
        )
        report.table(bench_scorers)
    report.h2("Timelines of the anomalous simulations")
    _timelines(
        report,
        tables["frames"],
        tables["failures"],
        tables["thresholds"],
        best,
        tables.get("simulations", pl.DataFrame()),
        max_timelines,
    )
    report.h2("Thresholds")
    report.p(
        "held-out FA: the share of nominal windows above the threshold fitted without their"
        " run (each nominal run left out in turn), with its 95 % Wilson interval; empty where a"
        " benchmark is calibrated on a single run."
    )
    th = rt.with_method(tables["thresholds"])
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
    return report
