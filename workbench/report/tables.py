"""The report's tables, computed from the evaluation's result tables (pure polars)."""

from __future__ import annotations

import re

import polars as pl

from workbench.evaluation import headlines
from workbench.evaluation.hard_negatives import ANOMALOUS_LEVEL, MATCHED_LEVEL
from workbench.evaluation.protocols import CORRECTED, DEFAULT_PROTOCOL, FAITHFUL, by_protocol
from workbench.evaluation.references import ALWAYS_ANOMALOUS, METHOD_KIND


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


def shown_protocol(table: pl.DataFrame) -> str:
    """The protocol a section shows: the default one when the table holds it, else the
    protocol of its first row."""
    present = table["protocol"].unique().to_list()
    return DEFAULT_PROTOCOL if DEFAULT_PROTOCOL in present else table["protocol"][0]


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
        kind_column(rows),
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
    if wide.filter(pl.col("benchmark") != "all")["benchmark"].n_unique() == 1:
        wide = wide.filter(pl.col("benchmark") != "all")  # "all" would repeat the one benchmark
    bench_order = pl.when(pl.col("benchmark") == "all").then(1).otherwise(0)
    return wide.sort(by_protocol("method", bench_order, "benchmark")).select(
        "protocol", "method", "kind", "confidence", "benchmark", *ordered
    )


def kind_column(df: pl.DataFrame) -> pl.Expr:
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


# The paper's methods by their labels: Deep Ensembles (de5, deep_ensemble, DE_5), MC-Dropout
# (mcd_s32, mc_dropout, MCD_S32), SelfOracle and ThirdEye, with any suffix after "_" or "-".
PAPER_METHOD = re.compile(
    r"^(de_?\d*|deep_?ensemble|mcd(_?s\d+)?|mc_?dropout|self_?oracle|third_?eye)([_-].*)?$",
    re.IGNORECASE,
)


def is_paper_method(label: str) -> bool:
    """Whether a method label names one of the paper's methods (:data:`PAPER_METHOD`)."""
    return PAPER_METHOD.match(label) is not None


def shown_pairs(comparisons: pl.DataFrame, which: str = "paper") -> pl.DataFrame:
    """The comparison rows a report shows: ``all`` of them, or (``paper``) the pairs of the
    paper's methods and each of them against always_anomalous, the reference its margin is
    taken over (the full table stays in comparisons.parquet)."""
    if which == "all" or comparisons.height == 0:
        return comparisons
    labels = set(comparisons["method_a"].to_list()) | set(comparisons["method_b"].to_list())
    paper = [m for m in labels if is_paper_method(m)]
    a, b = pl.col("method_a"), pl.col("method_b")
    both = a.is_in(paper) & b.is_in(paper)
    reference = (a.is_in(paper) & (b == ALWAYS_ANOMALOUS)) | (
        b.is_in(paper) & (a == ALWAYS_ANOMALOUS)
    )
    return comparisons.filter(both | reference)


def comparisons_table(
    comparisons: pl.DataFrame, best: pl.DataFrame, which: str = "paper"
) -> pl.DataFrame:
    """Pairwise comparisons over all benchmarks at the confidence level most methods do best
    at (every test; a row of a table written before the tests had one level a test row keeps
    its own), of the pairs :func:`shown_pairs` keeps."""
    comparisons = shown_pairs(comparisons, which)
    if comparisons.height == 0:
        return comparisons
    mode = best.group_by("protocol").agg(pl.col("confidence").mode().min().alias("level"))
    overall = comparisons.filter(pl.col("benchmark") == "all").join(mode, on="protocol")
    chosen = overall.filter(
        pl.col("confidence").is_null() | (pl.col("confidence") == pl.col("level"))
    )
    extra = [
        c
        for c in (
            pl.col("p_holm").round(4).alias("p Holm"),
            pl.col("a12").round(2).alias("A12"),
        )
        if c.meta.root_names()[0] in chosen.columns
    ]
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
        *extra,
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
        *keys, kind_column(a), "auc_roc", "auc_pr", "n_positive", "n_negative"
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


REFERENCE = "always_anomalous"


def interval_text(value: str, low: str, high: str, name: str) -> pl.Expr:
    """``value [low, high]`` in percent, one decimal (the value alone without an interval)."""

    def percent(column: str) -> pl.Expr:
        return (pl.col(column) * 100).round(1).cast(pl.String)

    text = pl.format("{} [{}, {}]", percent(value), percent(low), percent(high))
    return pl.coalesce(text, percent(value)).alias(name)


def operating_levels(summary: pl.DataFrame, operating: pl.DataFrame | None) -> pl.DataFrame:
    """Per protocol and method: the confidence level of the headline, chosen out of sample
    (``operating_points``: the level most folds of leave-one-family-out chose) where the table
    has one, else the in-sample best; ``choice`` says which."""
    best = best_confidence(summary).select(
        "protocol", "method", "confidence", pl.lit("in_sample").alias("choice")
    )
    if operating is None or operating.height == 0:
        return best
    out = (
        with_method(operating)
        .filter((pl.col("choice") == "out_of_sample") & pl.col("held_out").is_null())
        .select("protocol", "method", "confidence", "choice")
    )
    return pl.concat([out, best.join(out, on=["protocol", "method"], how="anti")])


def headline_points(summary: pl.DataFrame, operating: pl.DataFrame | None) -> pl.DataFrame:
    """Per protocol and method at its headline level (:func:`operating_levels`): precision,
    recall, F3 and FPR over all benchmarks (micro, mean over TTF) with their 95 % intervals
    (null columns when the evaluation drew none); references beside the methods (``kind``)."""
    s = with_method(summary)
    metrics = ("precision", "recall", "f3", "fpr")
    for m in metrics:
        for side in ("low", "high"):
            if f"{m}_ci_{side}" not in s.columns:
                s = s.with_columns(pl.lit(None, dtype=pl.Float64).alias(f"{m}_ci_{side}"))
    levels = operating_levels(s, operating)
    return (
        _overall(s, "micro")
        .join(levels, on=["protocol", "method", "confidence"])
        .select(
            "protocol",
            "method",
            kind_column(s),
            "choice",
            "confidence",
            *[c for m in metrics for c in (m, f"{m}_ci_low", f"{m}_ci_high")],
        )
        .sort(by_protocol("method"))
    )


def headline_table(
    points: pl.DataFrame, margins: pl.DataFrame | None, operating: pl.DataFrame | None
) -> pl.DataFrame:
    """The report's headline: :func:`headline_points` in percent with their intervals, the
    in-sample best level and F3 beside the out-of-sample ones, and the F3 margin over the
    ``always_anomalous`` reference with its paired interval (where the evaluation has one)."""
    table = points.select(
        "protocol",
        "method",
        kind_column(points),
        pl.col("confidence").alias("level"),
        "choice",
        interval_text("f3", "f3_ci_low", "f3_ci_high", "F3 [95 % CI]"),
        interval_text("precision", "precision_ci_low", "precision_ci_high", "Pr [95 % CI]"),
        interval_text("recall", "recall_ci_low", "recall_ci_high", "Re [95 % CI]"),
        interval_text("fpr", "fpr_ci_low", "fpr_ci_high", "FPR [95 % CI]"),
    )
    if operating is not None and operating.height:
        pooled = with_method(operating).filter(pl.col("held_out").is_null())
        wide = pooled.select(
            "protocol", "method", "choice", "confidence", (pl.col("f3") * 100).round(1)
        ).pivot(on="choice", index=["protocol", "method"], values=["confidence", "f3"])
        renamed = {
            "confidence_in_sample": "level in sample",
            "f3_in_sample": "F3 in sample",
            "f3_out_of_sample": "F3 out of sample",
        }
        keep = [c for c in renamed if c in wide.columns]
        table = table.join(
            wide.select("protocol", "method", *keep).rename({c: renamed[c] for c in keep}),
            on=["protocol", "method"],
            how="left",
        )
    if margins is not None and margins.height:
        margin = with_method(margins).filter((pl.col("level") == "all") & pl.col("ttf").is_null())
        table = table.join(
            margin.select(
                "protocol",
                "method",
                pl.col("confidence").alias("level"),
                interval_text(
                    "f3_margin", "f3_margin_ci_low", "f3_margin_ci_high", "ΔF3 vs reference"
                ),
                "failure_predictor",
            ),
            on=["protocol", "method", "level"],
            how="left",
        )
    return table
