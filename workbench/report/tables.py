"""The report's tables, computed from the evaluation's result tables (pure polars)."""

from __future__ import annotations

import polars as pl

from workbench.evaluation import headlines
from workbench.evaluation.hard_negatives import ANOMALOUS_LEVEL, MATCHED_LEVEL
from workbench.evaluation.protocols import CORRECTED, FAITHFUL, by_protocol
from workbench.evaluation.references import METHOD_KIND


def method_column(df: pl.DataFrame) -> pl.Expr:
    """A method is a model (``replicate``: one per score CSV) or else a scorer label."""
    if "model" in df.columns:
        return pl.col("model").alias("method")
    return pl.col("scorer").alias("method")


def with_method(df: pl.DataFrame) -> pl.DataFrame:
    if df.height == 0 or "method" in df.columns:
        return df
    return df.with_columns(method_column(df))


def _overall(summary: pl.DataFrame, averaging: str) -> pl.DataFrame:
    return summary.filter(
        (pl.col("level") == "all") & (pl.col("averaging") == averaging) & pl.col("ttf").is_null()
    )


def best_confidence(summary: pl.DataFrame, averaging: str = "micro") -> pl.DataFrame:
    """Per protocol and method: the confidence level with the highest F3 over every benchmark
    (pooled, averaged over TTF); ties go to the lower level."""
    best = headlines.best_confidence(
        with_method(summary), ["protocol", "method"], averaging=averaging
    )
    return best.select("protocol", "method", "confidence", pl.col("f3").alias("f3_all"))


def table_one(summary: pl.DataFrame, averaging: str = "micro") -> pl.DataFrame:
    """Table I of the paper: per protocol, method (at its best confidence) and benchmark:
    precision, recall and F3 (percent) for each TTF and their average.

    Returns:
        Columns ``protocol``, ``method``, ``confidence``, ``benchmark``, then
        ``Pr@<ttf>``, ``Re@<ttf>``, ``F3@<ttf>`` for every ttf and ``avg``.
    """
    s = with_method(summary)
    best = best_confidence(s, averaging)
    rows = s.filter((pl.col("level") != "simulation") & (pl.col("averaging") == averaging)).join(
        best.select("protocol", "method", "confidence"), on=["protocol", "method", "confidence"]
    )
    rows = rows.with_columns(
        pl.when(pl.col("ttf").is_null())
        .then(pl.lit("avg"))
        .otherwise(
            pl.col("ttf").cast(pl.Float64).map_elements(lambda v: f"{v:g}", return_dtype=pl.String)
        )
        .alias("ttf_label")
    )
    ttfs = [f"{v:g}" for v in sorted(rows["ttf"].drop_nulls().unique().to_list())] + ["avg"]
    long = rows.select(
        "protocol",
        "method",
        _kind(rows),
        "confidence",
        "benchmark",
        "ttf_label",
        (pl.col("precision") * 100).alias("Pr"),
        (pl.col("recall") * 100).alias("Re"),
        (pl.col("f3") * 100).alias("F3"),
    )
    wide = long.pivot(
        on="ttf_label",
        index=["protocol", "method", "kind", "confidence", "benchmark"],
        values=["Pr", "Re", "F3"],
    )
    ordered = []
    for t in ttfs:
        for m in ("Pr", "Re", "F3"):
            name = f"{m}_{t}"
            if name in wide.columns:
                ordered.append(pl.col(name).round(1).alias(f"{m}@{t}"))
    bench_order = pl.when(pl.col("benchmark") == "all").then(1).otherwise(0)
    return wide.sort(by_protocol("method", bench_order, "benchmark")).select(
        "protocol", "method", "kind", "confidence", "benchmark", *ordered
    )


def _kind(df: pl.DataFrame) -> pl.Expr:
    """``kind`` of a table's rows (``method`` for tables written before references existed)."""
    if "kind" in df.columns:
        return pl.col("kind")
    return pl.lit(METHOD_KIND).alias("kind")


def f3_by_confidence(summary: pl.DataFrame, averaging: str = "micro") -> pl.DataFrame:
    """F3 over every benchmark (averaged over TTF) per protocol, method and confidence (Fig. 5)."""
    s = with_method(summary)
    return (
        _overall(s, averaging)
        .select("protocol", "method", "confidence", "f3", "precision", "recall")
        .sort(by_protocol("method", "confidence"))
    )


def protocol_deltas(summary: pl.DataFrame) -> pl.DataFrame:
    """Per method and benchmark: recall and F3 under each protocol (macro over simulations, mean
    over TTF and confidence levels) and the change corrected - faithful, in percent
    (:func:`workbench.evaluation.headlines.protocol_deltas`)."""
    deltas = headlines.protocol_deltas(with_method(summary), "method")
    if deltas.height == 0:
        return deltas

    def percent(column: str, name: str) -> pl.Expr:
        return (pl.col(column) * 100).round(1).alias(name)

    return deltas.select(
        "method",
        "benchmark",
        percent(f"recall_{FAITHFUL}", f"Re {FAITHFUL}"),
        percent(f"recall_{CORRECTED}", f"Re {CORRECTED}"),
        percent("delta_recall", "ΔRe"),
        percent(f"f3_{FAITHFUL}", f"F3 {FAITHFUL}"),
        percent(f"f3_{CORRECTED}", f"F3 {CORRECTED}"),
        percent("delta_f3", "ΔF3"),
    )


def comparisons_table(comparisons: pl.DataFrame, best: pl.DataFrame) -> pl.DataFrame:
    """Pairwise comparisons over all benchmarks: Mann-Whitney U at the confidence level most
    methods do best at, and the paired Wilcoxon test with each method at its best level."""
    if comparisons.height == 0:
        return comparisons
    mode = best.group_by("protocol").agg(pl.col("confidence").mode().min().alias("level"))
    overall = comparisons.filter(pl.col("benchmark") == "all").join(mode, on="protocol")
    chosen = overall.filter(
        (pl.col("test") != "mann_whitney") | (pl.col("confidence") == pl.col("level"))
    )
    return chosen.select(
        "protocol",
        "test",
        pl.col("confidence_a").alias("conf a"),
        pl.col("confidence_b").alias("conf b"),
        "method_a",
        "method_b",
        "n_a",
        (pl.col("mean_f3_a") * 100).round(1).alias("F3 a"),
        (pl.col("mean_f3_b") * 100).round(1).alias("F3 b"),
        pl.col("p_value").round(4).alias("p"),
        "significant",
        pl.col("cohens_d").round(2).alias("d"),
        "effect_size",
    ).sort(by_protocol("test", "method_a", "method_b"))


def auc_table(auc: pl.DataFrame) -> pl.DataFrame:
    """Window-level AUC-ROC / AUC-PR per protocol, method, benchmark and TTF, with the mean of the
    per-simulation frame-level AUCs beside them."""
    if auc.height == 0:
        return auc
    a = with_method(auc)
    keys = ["protocol", "method", "benchmark", "ttf"]
    window = a.filter(pl.col("level") == "window").select(
        *keys, _kind(a), "auc_roc", "auc_pr", "n_positive", "n_negative"
    )
    for level, name in ((ANOMALOUS_LEVEL, "anomalous"), (MATCHED_LEVEL, "matched")):
        harder = a.filter(pl.col("level") == level).select(
            *keys,
            pl.col("auc_roc").alias(f"auc_roc_{name}"),
            pl.col("n_negative").alias(f"n_negative_{name}"),
        )
        if harder.height:
            window = window.join(harder, on=keys, how="left")
    frame = (
        a.filter(pl.col("level") == "frame")
        .group_by("protocol", "method", "benchmark", "ttf")
        .agg(
            pl.col("auc_roc").mean().alias("frame_auc_roc"),
            pl.col("auc_pr").mean().alias("frame_auc_pr"),
        )
    )
    return (
        window.join(frame, on=["protocol", "method", "benchmark", "ttf"], how="left")
        .with_columns(pl.col("^(frame_)?auc_(roc|pr).*$").round(3))
        .sort(by_protocol("method", "benchmark", "ttf"))
    )
