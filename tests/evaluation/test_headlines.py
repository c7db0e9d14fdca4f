"""Headline numbers: the best confidence level of a method, and the protocol deltas."""

from __future__ import annotations

import polars as pl
import pytest

from workbench.evaluation.headlines import best_confidence, headline, protocol_deltas


def _rows(protocol, scorer, benchmark, level, averaging, values):
    """Summary rows (TTF mean) of one method: confidence -> (recall, f3)."""
    return [
        {
            "protocol": protocol,
            "scorer": scorer,
            "benchmark": benchmark,
            "level": level,
            "averaging": averaging,
            "ttf": None,
            "confidence": c,
            "precision": 1.0,
            "recall": recall,
            "f3": f3,
        }
        for c, (recall, f3) in values.items()
    ]


def _summary():
    rows = []
    for level, bench in (("benchmark", "ood"), ("all", "all")):
        rows += _rows("corrected", "x", bench, level, "micro", {0.9: (0.5, 0.4), 0.99: (0.6, 0.4)})
        rows += _rows("icst2024", "x", bench, level, "micro", {0.9: (0.9, 0.8), 0.99: (0.7, 0.9)})
    rows += _rows(
        "corrected", "x", "ood", "benchmark", "macro", {0.9: (0.5, 0.3), 0.99: (0.3, 0.1)}
    )
    rows += _rows("icst2024", "x", "ood", "benchmark", "macro", {0.9: (0.9, 0.8), 0.99: (0.7, 0.6)})
    return pl.DataFrame(rows, schema_overrides={"ttf": pl.Float64})


def test_best_confidence_breaks_ties_to_the_lower_level_and_lists_faithful_first():
    best = best_confidence(_summary(), ["protocol", "scorer"])
    assert best.select("protocol", "confidence", "f3").rows() == [
        ("icst2024", 0.99, 0.9),
        ("corrected", 0.9, 0.4),  # 0.4 at both levels: the lower one
    ]
    assert headline(_summary())["benchmark"].to_list() == ["all", "ood", "all", "ood"]


def test_protocol_deltas_by_hand():
    d = protocol_deltas(_summary()).row(0, named=True)
    assert d["recall_corrected"] == pytest.approx(0.4) and d["recall_icst2024"] == pytest.approx(
        0.8
    )
    assert d["delta_recall"] == pytest.approx(-0.4) and d["delta_f3"] == pytest.approx(0.2 - 0.7)
    assert protocol_deltas(_summary().filter(pl.col("protocol") == "corrected")).height == 0
