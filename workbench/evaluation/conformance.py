"""Agreement of a faithful evaluation with the published results of the replication package.

A published row is one (model, confidence, simulation, TTF) with its counts of detected,
missed (``undetected``) and undetectable failures. A row is *exact* when all three counts here
equal the published ones; the recall of a row is ``detected / (detected + missed)``, 0 when
nothing is detected (the package's convention).
"""

from __future__ import annotations

import polars as pl

_ROW_KEYS = ["model", "simulation", "confidence", "ttf"]
_OUTCOMES = (("detected_ids", "detected"), ("undetected_ids", "missed"))
_COUNTS = ("detected", "missed", "undetectable")


def published_outcomes(published: pl.DataFrame) -> pl.DataFrame:
    """One row per published (model, simulation, confidence, ttf, onset) with its outcome
    (``detected`` | ``missed`` | ``undetectable``)."""
    parts = []
    for column, outcome in (*_OUTCOMES, ("undetectable_ids", "undetectable")):
        parts.append(
            published.select(*_ROW_KEYS, pl.col(column).alias("onset_frame"))
            .explode("onset_frame")
            .drop_nulls("onset_frame")
            .with_columns(pl.lit(outcome).alias("published"))
        )
    return pl.concat(parts)


def _recall(detected: pl.Expr, missed: pl.Expr) -> pl.Expr:
    return (
        pl.when(detected > 0)
        .then(detected.cast(pl.Float64) / (detected + missed).cast(pl.Float64))
        .otherwise(0.0)
    )


def conformance_rows(failures: pl.DataFrame, published: pl.DataFrame) -> pl.DataFrame:
    """Per published row: the published counts, the counts here, whether they are all equal
    (``exact``) and the difference of recall (here - published).

    Args:
        failures: ``failures`` table of an ``icst2024`` evaluation with a ``model`` column.
        published: ``workbench.io.icst2024_published.read_published_results``.
    """
    theirs = published.select(
        *_ROW_KEYS,
        pl.col("simulation").str.split("/").list.first().alias("benchmark"),
        pl.col("detected").alias("published_detected"),
        pl.col("undetected").alias("published_missed"),
        pl.col("undetectable").alias("published_undetectable"),
    )
    mine = failures.group_by(_ROW_KEYS).agg(
        *[(pl.col("outcome") == c).sum().cast(pl.Int64).alias(c) for c in _COUNTS]
    )
    rows = theirs.join(mine, on=_ROW_KEYS, how="left")
    exact = pl.all_horizontal(
        [(pl.col(c) == pl.col(f"published_{c}")).fill_null(False) for c in _COUNTS]
    )
    return rows.with_columns(
        exact.alias("exact"),
        (
            _recall(pl.col("detected"), pl.col("missed"))
            - _recall(pl.col("published_detected"), pl.col("published_missed"))
        ).alias("recall_difference"),
    ).sort(_ROW_KEYS)


def _threshold_errors(thresholds: pl.DataFrame, published: pl.DataFrame) -> pl.DataFrame:
    bench = published.with_columns(
        pl.col("simulation").str.split("/").list.first().alias("benchmark")
    )
    return (
        bench.group_by("model", "benchmark", "confidence")
        .agg(pl.col("threshold").first().alias("published_threshold"))
        .join(
            thresholds.select("model", "benchmark", "confidence", "threshold"),
            on=["model", "benchmark", "confidence"],
        )
        .with_columns(
            (
                (pl.col("threshold") - pl.col("published_threshold")).abs()
                / pl.col("published_threshold").abs()
            ).alias("rel")
        )
    )


_COLUMNS = (
    "model",
    "confidence",
    "max_threshold_rel_error",
    "n_thresholds",
    "n_rows",
    "n_exact",
    "exact_share",
    "max_recall_difference",
    "n_decided",
    "n_agree",
    "agreement",
    "n_all",
    "n_all_agree",
    "all_agreement",
)


def _per(
    keys: list[str], errors: pl.DataFrame, rows: pl.DataFrame, outcomes: pl.DataFrame
) -> pl.DataFrame:
    """Threshold errors, exact rows and outcome agreement per ``keys``."""
    decided = pl.col("published") != "undetectable"
    same = (pl.col("published") == pl.col("outcome")).fill_null(False)
    parts = [
        errors.group_by(keys).agg(
            pl.col("rel").max().alias("max_threshold_rel_error"),
            pl.col("rel").len().alias("n_thresholds"),
        ),
        rows.group_by(keys).agg(
            pl.len().alias("n_rows"),
            pl.col("exact").sum().alias("n_exact"),
            pl.col("recall_difference").abs().max().alias("max_recall_difference"),
        ),
        outcomes.group_by(keys).agg(
            decided.sum().alias("n_decided"),
            (decided & same).sum().alias("n_agree"),
            pl.len().alias("n_all"),
            same.sum().alias("n_all_agree"),
        ),
    ]
    joined = parts[0]
    for part in parts[1:]:
        joined = joined.join(part, on=keys, how="full", coalesce=True)
    return joined


def conformance(
    failures: pl.DataFrame, thresholds: pl.DataFrame, published: pl.DataFrame
) -> pl.DataFrame:
    """Per model and confidence, and per model over every confidence (``confidence`` null):
    threshold relative error, exact rows and outcome agreement.

    Args:
        failures: ``failures`` table of an ``icst2024`` evaluation with a ``model`` column.
        thresholds: its ``thresholds`` table (``model`` column).
        published: ``workbench.io.icst2024_published.read_published_results``.

    Returns:
        Columns ``model``, ``confidence``, ``max_threshold_rel_error``, ``n_thresholds``,
        ``n_rows`` (published rows), ``n_exact`` (rows whose three counts all agree),
        ``exact_share``, ``max_recall_difference`` (largest absolute difference of a row's
        recall, a fraction), ``n_decided`` (failures published as detected or missed),
        ``n_agree`` (of those, same outcome here), ``agreement``, ``n_all``, ``n_all_agree``
        (every outcome, undetectable included), ``all_agreement``.
    """
    if published.height == 0:
        return pl.DataFrame()
    errors = _threshold_errors(thresholds, published)
    rows = conformance_rows(failures, published)
    mine = failures.select(*_ROW_KEYS, "onset_frame", "outcome")
    outcomes = published_outcomes(published).join(mine, on=[*_ROW_KEYS, "onset_frame"], how="left")
    per_level = _per(["model", "confidence"], errors, rows, outcomes)
    per_model = _per(["model"], errors, rows, outcomes).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("confidence")
    )
    counts = ("n_thresholds", "n_rows", "n_exact", "n_decided", "n_agree", "n_all", "n_all_agree")
    return (
        pl.concat([per_level, per_model], how="diagonal_relaxed")
        .with_columns(
            (pl.col("n_exact") / pl.col("n_rows")).alias("exact_share"),
            (pl.col("n_agree") / pl.col("n_decided")).alias("agreement"),
            (pl.col("n_all_agree") / pl.col("n_all")).alias("all_agreement"),
            pl.col(*counts).cast(pl.Int64),
        )
        .select(_COLUMNS)
        .sort("model", "confidence", nulls_last=True)
    )
