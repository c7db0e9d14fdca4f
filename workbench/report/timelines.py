"""The report's gallery of run timelines: for each method, the runs that tell most about it.

Drawing every (simulation, method) pair buries the telling runs among routine ones. The gallery
draws, per method at its headline level and under the default protocol: the failing run it
warned earliest of (largest lead), the failing run it warned latest of or missed (smallest
lead), and the failure-free anomalous run where it alarmed most (its false alarms). References
are left out: their timelines are the condition's, not a prediction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.evaluation.frames import NS_PER_S
from workbench.evaluation.references import REFERENCE_KIND
from workbench.report import figures
from workbench.report import tables as rt

if TYPE_CHECKING:
    from workbench.report.document import Report

PICKS = (
    ("largest_lead", "failing run warned earliest"),
    ("smallest_lead", "failing run warned latest or missed"),
    ("most_alarms", "failure-free anomalous run with the most alarms"),
)


def run_leads(alarms: pl.DataFrame, failures: pl.DataFrame, frames: pl.DataFrame) -> pl.DataFrame:
    """Per row of ``alarms``: ``lead_s``, seconds from the run's first alarm (after the warm-up)
    to its first failure onset (negative: the alarm came after it; null: a failing run without
    an alarm, or a failure-free run)."""
    starts = frames.group_by("simulation").agg(pl.col("t_ns").min().alias("_t0"))
    onsets = (
        failures.group_by("simulation")
        .agg(pl.col("onset_t_ns").min().alias("_onset"))
        .join(starts, on="simulation")
        .select("simulation", ((pl.col("_onset") - pl.col("_t0")) / NS_PER_S).alias("_onset_s"))
    )
    return (
        alarms.join(onsets, on="simulation", how="left")
        .with_columns((pl.col("_onset_s") - pl.col("first_alarm_s")).alias("lead_s"))
        .drop("_onset_s")
    )


def gallery_picks(
    alarms: pl.DataFrame,
    failures: pl.DataFrame,
    frames: pl.DataFrame,
    levels: pl.DataFrame,
    protocol: str,
) -> list[dict[str, Any]]:
    """The gallery's runs: per method (``levels``: protocol, method, confidence), up to one run
    for each of :data:`PICKS`, each a dict with ``method``, ``scorer``, ``simulation``,
    ``benchmark``, ``confidence``, ``pick`` and ``lead_s``/``alarm_windows``."""
    rows = rt.with_method(alarms).filter(
        (pl.col("protocol") == protocol)
        & (pl.col("role") == "anomalous")
        & (pl.col("kind") != REFERENCE_KIND)
    )
    rows = rows.join(
        levels.filter(pl.col("protocol") == protocol).select("method", "confidence"),
        on=["method", "confidence"],
    )
    if rows.height == 0:
        return []
    rows = run_leads(rows, failures.filter(pl.col("protocol") == protocol), frames)
    picks: list[dict[str, Any]] = []
    for method in sorted(rows["method"].unique().to_list()):
        mine = rows.filter(pl.col("method") == method)
        failing = mine.filter(pl.col("failures") > 0)
        # a missed failure (no alarm at all) is later than any alarm: it sorts as -inf lead
        ranked = failing.with_columns(pl.col("lead_s").fill_null(-np.inf).alias("_rank"))
        chosen = {
            "largest_lead": ranked.filter(pl.col("lead_s").is_not_null())
            .sort("_rank", "simulation", descending=[True, False])
            .head(1),
            "smallest_lead": ranked.sort("_rank", "simulation").head(1),
            "most_alarms": mine.filter((pl.col("failures") == 0) & pl.col("alarmed"))
            .sort("alarm_windows", "simulation", descending=[True, False])
            .head(1),
        }
        seen: set[str] = set()
        for pick, _ in PICKS:
            for row in chosen[pick].iter_rows(named=True):
                if row["simulation"] in seen:
                    continue  # one failing run can be both the earliest and the latest warned
                seen.add(row["simulation"])
                picks.append({**row, "pick": pick})
    return picks


def _same_confidence(confidence: float) -> pl.Expr:
    return (pl.col("confidence") - confidence).abs() < 1e-12


def _fps_of(sims: pl.DataFrame, protocol: str) -> dict[str, float]:
    """simulation -> the protocol's fps of the simulation."""
    if sims.height == 0:
        return {}
    rows = sims.filter(pl.col("protocol") == protocol)
    return dict(zip(rows["simulation"].to_list(), rows["fps"].to_list(), strict=True))


def timeline_png(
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
    summary = ", ".join(f"{o}: {n}" for o, n in counts.iter_rows()) or "no failure"
    return figures.timeline_figure(
        f["t_ns"].to_numpy() / 1e9,
        f[column].fill_null(np.nan).to_numpy(),
        f["off_track"].to_numpy(),
        float(th["threshold"][0]) if th.height else float("nan"),
        fl,
        float(fps),
        f"{sim} — {method} (confidence {confidence:g}, protocol {protocol}); {summary}",
    )


def _caption(row: dict[str, Any]) -> str:
    what = dict(PICKS)[row["pick"]]
    lead = row.get("lead_s")
    if row["pick"] == "most_alarms":
        detail = f"{row['alarm_windows']} alarm windows, nothing to warn of"
    elif lead is None:
        detail = "no alarm before or after the failure"
    elif lead >= 0:
        detail = f"first alarm {lead:.1f} s before the first failure"
    else:
        detail = f"first alarm {-lead:.1f} s after the first failure"
    return (
        f"{row['method']}, {what}: {row['simulation']} ({detail}). Look at where the score"
        " (line) crosses the threshold (dashed) against the failure onsets (red) and the"
        " detection windows per TTF (bars, bottom up)."
    )


def timeline_gallery(
    report: Report,
    tables: dict[str, pl.DataFrame],
    levels: pl.DataFrame,
    max_timelines: int,
) -> None:
    """Append the gallery (at most ``max_timelines`` figures) to ``report``."""
    failures = rt.with_method(tables["failures"])
    alarms = tables.get("alarms")
    if failures.height == 0 or alarms is None or alarms.height == 0 or max_timelines == 0:
        report.p("No timeline drawn (no anomalous run, no alarms table or --max-timelines 0).")
        return
    frames = tables["frames"]
    frames = rt.with_method(frames) if "model" in frames.columns else frames
    thresholds = rt.with_method(tables["thresholds"])
    protocol = rt.shown_protocol(failures)
    picks = gallery_picks(alarms, failures, frames, levels, protocol)
    if len(picks) > max_timelines:
        message = (
            f"Showing {max_timelines} of {len(picks)} gallery timelines; raise --max-timelines"
            " for more."
        )
        report.p(message)
        report.notes.append(message)
        picks = picks[:max_timelines]
    fps_of = _fps_of(tables.get("simulations", pl.DataFrame()), protocol)
    for k, row in enumerate(picks):
        png = timeline_png(
            row, frames, failures, thresholds, protocol, fps_of.get(row["simulation"], 1.0)
        )
        if png is not None:
            report.figure(png, f"timeline_{k:03d}", _caption(row))
