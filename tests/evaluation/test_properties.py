"""Invariants of both protocols over random simulations (hypothesis)."""

from __future__ import annotations

import numpy as np
import polars as pl
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.evaluation import EvaluationConfig, evaluate_frames


@st.composite
def campaigns(draw):
    n = draw(st.integers(60, 160))
    k = draw(st.integers(0, 5))
    onsets = sorted(set(draw(st.lists(st.integers(1, n - 1), min_size=k, max_size=k))))
    run = draw(st.integers(1, 15))
    seed = draw(st.integers(0, 10_000))
    scale = draw(st.floats(0.5, 3.0))
    return n, onsets, run, seed, scale


def _frames(n, onsets, run, seed, scale):
    rng = np.random.default_rng(seed)
    anomalous = make_frames("anom", scores=rng.gamma(4.0, 0.25 * scale, n), onsets=onsets, run=run)
    # onsets that a long run swallowed are not onsets any more: count them from the series
    off = anomalous["off_track"].to_numpy()
    true_onsets = int((off[1:] & ~off[:-1]).sum())
    return pl.concat(
        [make_frames("nom", scores=nominal_scores(200, seed + 1), role="nominal"), anomalous]
    ), true_onsets


CONFIGS = [
    EvaluationConfig(ttfs=(1, 2, 3)),
    EvaluationConfig(ttfs=(1, 2, 3), protocol="icst2024", fps=10),
    EvaluationConfig(ttfs=(1, 2), protocol="icst2024", fps=10, aggregation="mean"),
]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(campaigns())
def test_outcomes_add_up_to_onsets_and_higher_confidence_never_adds_detections(case):
    frames, n_onsets = _frames(*case)
    for config in CONFIGS:
        result = evaluate_frames(frames, config, compare=False)
        f = result.failures
        counts = f.group_by("confidence", "ttf").len()
        assert counts.height == (len(config.confidences) * len(config.ttfs) if n_onsets else 0)
        assert (counts["len"] == n_onsets).all()
        summary = result.summary.filter(
            (pl.col("level") == "simulation") & pl.col("ttf").is_not_null()
        )
        assert ((summary["tp"] + summary["fn"] + summary["undetectable"]) == n_onsets).all()
        detected = {
            c: set(
                f.filter((pl.col("confidence") == c) & (pl.col("outcome") == "detected"))
                .select("ttf", "failure")
                .iter_rows()
            )
            for c in config.confidences
        }
        levels = sorted(config.confidences)
        for low, high in zip(levels, levels[1:], strict=False):
            assert detected[high] <= detected[low]
        # undetectability does not depend on the threshold
        undetectable = (
            f.filter(pl.col("outcome") == "undetectable")
            .group_by("ttf", "failure")
            .agg(pl.col("confidence").n_unique())
        )
        assert (undetectable["confidence"] == len(levels)).all()
        for metric in ("precision", "recall", "f3", "fpr"):
            assert result.summary[metric].is_between(0.0, 1.0).all()
