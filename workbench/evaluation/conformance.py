"""Agreement of a faithful evaluation with the published results of the replication package."""

from __future__ import annotations

import polars as pl


def published_outcomes(published: pl.DataFrame) -> pl.DataFrame:
    """One row per published (model, simulation, confidence, ttf, onset) with its outcome
    (``detected`` | ``missed`` | ``undetectable``)."""
    parts = []
    for column, outcome in (
        ("detected_ids", "detected"),
        ("undetected_ids", "missed"),
        ("undetectable_ids", "undetectable"),
    ):
        parts.append(
            published.select(
                "model", "simulation", "confidence", "ttf", pl.col(column).alias("onset_frame")
            )
            .explode("onset_frame")
            .drop_nulls("onset_frame")
            .with_columns(pl.lit(outcome).alias("published"))
        )
    return pl.concat(parts)


def conformance(
    failures: pl.DataFrame, thresholds: pl.DataFrame, published: pl.DataFrame
) -> pl.DataFrame:
    """Per model and confidence: threshold relative error and outcome agreement.

    Args:
        failures: ``failures`` table of an ``icst2024`` evaluation with a ``model`` column.
        thresholds: its ``thresholds`` table (``model`` column).
        published: ``workbench.io.icst2024.read_published_results``.

    Returns:
        Columns ``model``, ``confidence``, ``max_threshold_rel_error``, ``n_decided`` (failures
        published as detected or missed), ``n_agree`` (of those, same outcome here),
        ``agreement``, ``n_all``, ``n_all_agree`` (undetectable included).
    """
    if published.height == 0:
        return pl.DataFrame()
    bench = published.with_columns(
        pl.col("simulation").str.split("/").list.first().alias("benchmark")
    )
    th = (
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
        .group_by("model", "confidence")
        .agg(pl.col("rel").max().alias("max_threshold_rel_error"), pl.len().alias("n_thresholds"))
    )
    mine = failures.select("model", "simulation", "confidence", "ttf", "onset_frame", "outcome")
    joined = published_outcomes(published).join(
        mine, on=["model", "simulation", "confidence", "ttf", "onset_frame"], how="left"
    )
    outcomes = joined.group_by("model", "confidence").agg(
        (pl.col("published") != "undetectable").sum().alias("n_decided"),
        ((pl.col("published") != "undetectable") & (pl.col("published") == pl.col("outcome")))
        .sum()
        .alias("n_agree"),
        pl.len().alias("n_all"),
        (pl.col("published") == pl.col("outcome")).sum().alias("n_all_agree"),
    )
    return (
        th.join(outcomes, on=["model", "confidence"], how="full", coalesce=True)
        .with_columns((pl.col("n_agree") / pl.col("n_decided")).alias("agreement"))
        .sort("model", "confidence")
    )
