"""The report's first section: which method predicts failures, against which reference, with
what uncertainty and at what cost — one paragraph and one table, both generated from the data.

The answer is given under the default (corrected) protocol: it counts false alarms in anomalous
runs too, so detecting the condition alone does not score as prediction (under the faithful
protocol ``always_anomalous`` scores F3 = 100 %). Each method stands at its out-of-sample
operating point (:func:`workbench.report.tables.operating_levels`); a method is called a
predictor only when its F3 margin over ``always_anomalous`` has a 95 % interval above zero.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import polars as pl

from workbench.evaluation.references import ALWAYS_ANOMALOUS, METHOD_KIND, REFERENCE_KIND
from workbench.report import tables as rt
from workbench.report.claims import AUC_CI, anomalous_auc_bounds, anomalous_auc_rows

if TYPE_CHECKING:
    from workbench.report.document import Report

# the bench row of a method is its label's or the longest bench case its label starts with
# (thirdeye_avg -> thirdeye); batch 1 is the online setting: one frame at a time
COST_BATCH = 1


def _interval(value: float | None, low: float | None, high: float | None, scale: float) -> str:
    if value is None:
        return "n/a"
    digits = 1 if scale == 100 else 2
    text = f"{value * scale:.{digits}f}"
    if low is None or high is None:
        return text
    return f"{text} [{low * scale:.{digits}f}, {high * scale:.{digits}f}]"


def _anomalous_aucs(auc: pl.DataFrame | None, protocol: str) -> dict[str, str]:
    """method -> the window AUC-ROC against anomalous negatives per TTF, as text."""
    if auc is None or auc.height == 0:
        return {}
    rows = anomalous_auc_rows(auc, protocol)  # the pooled "all" rows where there are some
    out: dict[str, str] = {}
    benchmarks = rows["benchmark"].n_unique()
    for method in rows["method"].unique().to_list():
        mine = rows.filter(pl.col("method") == method).sort("ttf", "benchmark")
        if benchmarks == 1:
            cells = [
                f"{r['ttf']:g} s: " + _interval(r["auc_roc"], *(r[c] for c in AUC_CI), 1)
                for r in mine.iter_rows(named=True)
            ]
        else:  # results written before the pooled rows: the benchmarks' range, no interval
            per_ttf = mine.group_by("ttf", maintain_order=True).agg(
                pl.col("auc_roc").min().alias("lo"), pl.col("auc_roc").max().alias("hi")
            )
            cells = [
                f"{r['ttf']:g} s: {r['lo']:.2f}–{r['hi']:.2f} over {benchmarks} benchmarks"
                for r in per_ttf.iter_rows(named=True)
            ]
        out[method] = "; ".join(cells)
    return out


def _failure_free_alarms(
    alarms: pl.DataFrame | None, levels: pl.DataFrame, protocol: str
) -> dict[str, str]:
    """method -> "k of n" failure-free anomalous runs with an alarm at the method's level."""
    if alarms is None or alarms.height == 0:
        return {}
    free = pl.col("failures") == 0
    rows = (
        rt.with_method(alarms)
        .filter((pl.col("protocol") == protocol) & (pl.col("role") == "anomalous"))
        .join(levels.select("method", "confidence"), on=["method", "confidence"])
        .group_by("method")
        .agg(
            pl.col("simulation").filter(free & pl.col("alarmed")).n_unique().alias("k"),
            pl.col("simulation").filter(free).n_unique().alias("n"),
        )
    )
    return {
        r["method"]: f"{r['k']} of {r['n']}" if r["n"] else "none evaluated"
        for r in rows.iter_rows(named=True)
    }


def _costs(bench: pl.DataFrame | None, methods: list[str]) -> dict[str, str]:
    """method -> ms per frame at batch 1 from ``bench_scorers`` (the label's bench case)."""
    if bench is None or bench.height == 0 or "case" not in bench.columns:
        return {}
    rows = bench.filter(pl.col("batch") == COST_BATCH)
    ms = dict(zip(rows["case"].to_list(), rows["ms_per_frame"].to_list(), strict=True))
    out = {}
    for method in methods:
        cases = [c for c in ms if method == c or method.startswith(f"{c}_")]
        if cases:
            out[method] = f"{ms[max(cases, key=len)]:.1f}"
    return out


def _margins(margins: pl.DataFrame | None, levels: pl.DataFrame, protocol: str) -> pl.DataFrame:
    """Per method at its level: the F3 margin over always_anomalous (all benchmarks, mean over
    TTF) with its interval and the verdict."""
    keys = ["method", "f3_margin", "f3_margin_ci_low", "f3_margin_ci_high", "failure_predictor"]
    if margins is None or margins.height == 0:
        floats = {k: pl.Float64 for k in keys[1:-1]}
        return pl.DataFrame(schema={"method": pl.String, **floats, keys[-1]: pl.Boolean})
    return (
        rt.with_method(margins)
        .filter(
            (pl.col("protocol") == protocol) & (pl.col("level") == "all") & pl.col("ttf").is_null()
        )
        .join(levels.select("method", "confidence"), on=["method", "confidence"])
        .select(*keys)
    )


def answer_rows(
    tables: dict[str, pl.DataFrame],
    bench: pl.DataFrame | None = None,
    points: pl.DataFrame | None = None,
) -> tuple[str, pl.DataFrame]:
    """(protocol, one row per method and reference at its headline level): F3, recall and the
    margin over always_anomalous with their intervals, the verdict, the AUC against anomalous
    negatives, the failure-free anomalous runs with an alarm and the cost per frame.
    ``points``: :func:`~workbench.report.tables.headline_points` when the caller has them."""
    summary = tables["summary"]
    protocol = rt.shown_protocol(summary)
    if points is None:
        points = rt.headline_points(summary, tables.get("operating_points"))
    points = points.filter(pl.col("protocol") == protocol)
    levels = points.select("protocol", "method", "confidence")
    rows = points.join(
        _margins(tables.get("margins"), levels, protocol), on="method", how="left"
    ).sort(pl.col("kind") == REFERENCE_KIND, pl.col("f3"), descending=[False, True])
    return protocol, rows.with_columns(
        pl.col("method")
        .replace_strict(_anomalous_aucs(tables.get("auc"), protocol), default=None)
        .alias("auc_anomalous"),
        pl.col("method")
        .replace_strict(_auc_above_chance(tables.get("auc"), protocol), default=None)
        .alias("auc_above_chance"),
        pl.col("method")
        .replace_strict(_failure_free_alarms(tables.get("alarms"), levels, protocol), default=None)
        .alias("failure_free_alarmed"),
        pl.col("method")
        .replace_strict(_costs(bench, rows["method"].to_list()), default=None)
        .alias("ms_per_frame"),
    )


def answer_table(rows: pl.DataFrame) -> pl.DataFrame:
    """:func:`answer_rows` as the report shows it (percent, intervals in brackets)."""
    cells: list[dict[str, Any]] = []
    for r in rows.iter_rows(named=True):
        reference = r["method"] == ALWAYS_ANOMALOUS
        cells.append(
            {
                "method": r["method"],
                "kind": r["kind"],
                "level": r["confidence"],
                "chosen": r["choice"].replace("_", " "),
                "F3 % [95 % CI]": _interval(r["f3"], r["f3_ci_low"], r["f3_ci_high"], 100),
                "recall % [95 % CI]": _interval(
                    r["recall"], r["recall_ci_low"], r["recall_ci_high"], 100
                ),
                "ΔF3 vs always_anomalous, pp [95 % CI]": "(the reference)"
                if reference
                else _interval(r["f3_margin"], r["f3_margin_ci_low"], r["f3_margin_ci_high"], 100),
                "AUC vs anomalous negatives [95 % CI]": r["auc_anomalous"] or "n/a",
                "failure-free anomalous runs alarmed": r["failure_free_alarmed"] or "n/a",
                "ms/frame (batch 1)": r["ms_per_frame"] or "not measured",
            }
        )
    return pl.DataFrame(cells)


def _auc_above_chance(auc: pl.DataFrame | None, protocol: str) -> dict[str, bool]:
    """Per method: whether its AUC against anomalous negatives has a 95 % lower bound above 0.5
    at every TTF (the claims rule's second half, :mod:`workbench.report.claims`)."""
    if auc is None or auc.height == 0:
        return {}
    bounds = anomalous_auc_bounds(auc, protocol).drop_nulls("auc_ci_low_min")
    return {m: low > 0.5 for m, low in bounds.iter_rows()}


def _verdict(r: dict[str, Any]) -> str:
    margin = _interval(r["f3_margin"], r["f3_margin_ci_low"], r["f3_margin_ci_high"], 100)
    if r["f3_margin"] is None:
        return f"{r['method']}: no margin over always_anomalous (no reference rows)"
    if r["failure_predictor"] and r.get("auc_above_chance") is False:
        # the claims rule: beating the reference on F3 is not enough when the windows before a
        # failure rank no higher than anomalous driving that does not fail
        return (
            f"{r['method']} beats always_anomalous (ΔF3 {margin} pp), but its AUC against "
            "anomalous negatives is not above 0.5 at every TTF: not called a failure predictor"
        )
    if r["failure_predictor"]:
        return f"{r['method']} beats always_anomalous (ΔF3 {margin} pp): a failure predictor"
    if r["f3_margin_ci_high"] is not None and r["f3_margin_ci_high"] < 0:
        return f"{r['method']} does worse than always_anomalous (ΔF3 {margin} pp)"
    return f"{r['method']} does not beat always_anomalous (ΔF3 {margin} pp, the interval holds 0)"


# Below this many clusters of anomalous runs a cluster bootstrap has few distinct resamples
# (3 clusters: 10 multisets), so its intervals are coarse whatever the data: the answer says so.
FEW_CLUSTERS = 10


def anomalous_clusters(frames: pl.DataFrame, cluster_by: str) -> int:
    """How many bootstrap clusters the anomalous runs of a frame table form."""
    from workbench.evaluation.uncertainty import simulation_clusters

    anomalous = frames.filter(pl.col("role") == "anomalous")
    if anomalous.height == 0:
        return 0
    return simulation_clusters(anomalous, cluster_by)["cluster"].n_unique()


def answer_paragraph(
    protocol: str, rows: pl.DataFrame, run: dict[str, Any], clusters: int | None = None
) -> str:
    """The answer in words, generated from :func:`answer_rows`; ``clusters``: the number of
    bootstrap clusters of anomalous runs (a caveat below :data:`FEW_CLUSTERS`)."""
    methods = rows.filter(pl.col("kind") == METHOD_KIND)
    reference = rows.filter(pl.col("method") == ALWAYS_ANOMALOUS)
    drawn = run.get("bootstrap") or {}
    parts = [
        f"Under the {protocol} protocol (false alarms counted in anomalous runs too), each"
        " method at the confidence level chosen out of sample (leave one condition family"
        " out) where the evaluation has one:"
    ]
    if methods.height == 0:
        parts.append("no method was evaluated, only references.")
    else:
        parts.append("; ".join(_verdict(r) for r in methods.iter_rows(named=True)) + ".")
    if reference.height:
        ref = reference.row(0, named=True)
        parts.append(
            "always_anomalous, which alarms on every window of every anomalous run, scores F3"
            f" {_interval(ref['f3'], ref['f3_ci_low'], ref['f3_ci_high'], 100)} %: a method"
            " below it detects the condition, not the coming failure."
        )
    if drawn:
        parts.append(
            f"Intervals: 95 % cluster bootstrap, {drawn.get('n', '?')} replicates by"
            f" {drawn.get('cluster_by', '?')}."
        )
        if clusters is not None and clusters < FEW_CLUSTERS:
            parts.append(
                f"The anomalous runs form only {clusters} such clusters: the bootstrap has few"
                " distinct resamples, so these intervals are coarse, and no verdict on so few"
                " runs holds beyond them."
            )
    else:
        parts.append(
            "No interval was drawn (evaluate --bootstrap 0): no method can be called a predictor."
        )
    return " ".join(parts)


def answer_section(
    report: Report,
    tables: dict[str, pl.DataFrame],
    run: dict[str, Any],
    bench: pl.DataFrame | None = None,
    points: pl.DataFrame | None = None,
) -> None:
    """Append the "Answer" section: the paragraph, then the table."""
    protocol, rows = answer_rows(tables, bench, points)
    report.h2("Answer")
    if rows.height == 0:
        report.p("The results hold no summary row to answer from.")
        return
    drawn = run.get("bootstrap") or {}
    clusters = (
        anomalous_clusters(tables["frames"], drawn.get("cluster_by", "family")) if drawn else None
    )
    report.p(answer_paragraph(protocol, rows, run, clusters))
    report.table(answer_table(rows))
    report.p(
        "ΔF3: F3 minus always_anomalous's F3 on the same bootstrap draws, in percentage points;"
        " AUC: window AUC-ROC of the pre-failure windows against the eligible windows of the"
        " anomalous runs, per time to failure; failure-free anomalous runs alarmed: runs of an"
        " anomalous condition without a failure that raised at least one alarm (each an"
        " unneeded fail-safe); cost: median ms per frame of `bench scorers` at batch"
        " 1 when the results folder holds bench_scorers.parquet."
    )
