"""Headline numbers of a ``summary`` table: each method at its best confidence level, and what
the corrected protocol changes against the faithful one. The CLI, the report and the benchmark
script all take them from here."""

from __future__ import annotations

from collections.abc import Sequence

import polars as pl

from workbench.evaluation.protocols import CORRECTED, FAITHFUL, by_protocol


def best_confidence(
    summary: pl.DataFrame,
    keys: Sequence[str],
    *,
    levels: Sequence[str] = ("all",),
    averaging: str = "micro",
) -> pl.DataFrame:
    """Per ``keys``: the confidence level with the highest F3 (averaged over TTF) among the
    ``levels`` rows of ``averaging``; ties go to the lower level.

    Returns:
        Columns ``keys``, ``confidence``, ``precision``, ``recall``, ``f3``, sorted by ``keys``.
    """
    keys = list(keys)
    # keys in order, protocols in registration order (faithful first), then the best F3
    sort_keys = [part for k in keys for part in (by_protocol() if k == "protocol" else [k])]
    sort_keys += ["f3", "confidence"]
    rows = summary.filter(
        pl.col("level").is_in(list(levels))
        & (pl.col("averaging") == averaging)
        & pl.col("ttf").is_null()
    )
    return (
        rows.sort(
            sort_keys, descending=[False] * (len(sort_keys) - 2) + [True, False], nulls_last=True
        )
        .group_by(keys, maintain_order=True)
        .first()
        .select(*keys, "confidence", "precision", "recall", "f3")
    )


def headline(summary: pl.DataFrame) -> pl.DataFrame:
    """What ``evaluate`` prints: per (model,) protocol, scorer and benchmark (and ``all``) the
    best confidence level's precision, recall and F3 (micro, averaged over TTF)."""
    keys = [k for k in ("model", "protocol", "scorer", "benchmark") if k in summary.columns]
    return best_confidence(summary, keys, levels=("benchmark", "all"))


def protocol_deltas(summary: pl.DataFrame, method: str = "scorer") -> pl.DataFrame:
    """Per method and benchmark: recall and F3 under each protocol (macro over simulations,
    mean over TTF and confidence levels) and the change corrected - faithful.

    Args:
        summary: a ``summary`` table holding both protocols.
        method: the column that names a method (``scorer``; ``model`` for ``replicate``).

    Returns:
        Columns ``method``, ``benchmark``, ``recall_<faithful>``, ``recall_<corrected>``,
        ``delta_recall``, ``f3_<faithful>``, ``f3_<corrected>``, ``delta_f3`` (fractions);
        empty when the summary lacks either protocol.
    """
    if not {FAITHFUL, CORRECTED} <= set(summary["protocol"].unique().to_list()):
        return pl.DataFrame()
    macro = summary.filter(
        pl.col("protocol").is_in([FAITHFUL, CORRECTED])
        & (pl.col("level") == "benchmark")
        & (pl.col("averaging") == "macro")
        & pl.col("ttf").is_null()
    )
    mean = macro.group_by(method, "benchmark", "protocol").agg(pl.col("recall", "f3").mean())
    wide = mean.pivot(on="protocol", index=[method, "benchmark"], values=["recall", "f3"])
    return wide.select(
        method,
        "benchmark",
        f"recall_{FAITHFUL}",
        f"recall_{CORRECTED}",
        (pl.col(f"recall_{CORRECTED}") - pl.col(f"recall_{FAITHFUL}")).alias("delta_recall"),
        f"f3_{FAITHFUL}",
        f"f3_{CORRECTED}",
        (pl.col(f"f3_{CORRECTED}") - pl.col(f"f3_{FAITHFUL}")).alias("delta_f3"),
    ).sort(method, "benchmark")
