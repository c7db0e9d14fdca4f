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


def _metric_sections(report: Report, tables: dict[str, pl.DataFrame], best: pl.DataFrame) -> None:
    """Table I, Fig. 5, the protocol deltas, conformance, comparisons and AUCs."""
    summary = tables["summary"]
    report.h2("Table I: precision, recall and F3 per benchmark and time to failure")
    report.p(
        "Each method at its best confidence level (highest F3 over all benchmarks, mean over TTF)."
    )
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
    report.h2("Comparisons between methods (per-simulation F3, Cohen's d)")
    report.p(
        "mann_whitney: Mann-Whitney U over per-simulation F3 (mean over TTF), both methods at"
        " the same confidence level; wilcoxon: paired Wilcoxon signed-rank test over"
        " (simulation, TTF) rows, each method at its best confidence level (what the"
        " replication package's notebook ran). Simulations without a detectable failure are"
        " left out."
    )
    comparisons = rt.comparisons_table(tables.get("comparisons", pl.DataFrame()), best)
    if comparisons.height:
        report.table(comparisons)
    else:
        report.p("Only one method: nothing to compare.")
    if "auc" in tables and tables["auc"].height:
        report.h2("Threshold-free metrics")
        report.p(
            "Window level: detection windows of detectable failures against nominal windows."
            " frame_*: mean over simulations of the per-frame variant of the replication"
            " package."
        )
        report.table(rt.auc_table(tables["auc"]))


def _condition_sections(
    report: Report, tables: dict[str, pl.DataFrame], best: pl.DataFrame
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
    rows = sections.intensity_rows(frames, tables["windows"], tables["thresholds"], best)
    if rows.height == 0:
        return
    report.h2("Intensity at the first failure and the first alarm (ramped runs)")
    report.p(
        f"Runs whose condition thickens during the run; protocol {DEFAULT_PROTOCOL}, each method"
        " at its best confidence level. The first alarm is the end of the first window at or"
        " above the threshold; lead: seconds from it to the first failure (negative: after)."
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
) -> Report:
    """The whole report from the result tables (``summary``, ``thresholds``, ``failures``,
    ``frames``, ``comparisons``; ``auc``, ``simulations``, ``conformance``, ``windows`` when
    present) and the summaries of fail-safe studies (``study failsafe --json``)."""
    summary = tables["summary"]
    report = Report(title=f"Failure prediction: {run.get('command', 'evaluation')}")
    _overview(report, summary, run)
    best = rt.best_confidence(summary)
    _metric_sections(report, tables, best)
    if "windows" in tables:
        _condition_sections(report, tables, best)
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
    th = rt.with_method(tables["thresholds"]).select(
        "protocol", "method", "benchmark", "confidence", "threshold", "shape", "scale", "n_windows"
    )
    report.table(th.sort(by_protocol("method", "benchmark", "confidence")))
    return report
