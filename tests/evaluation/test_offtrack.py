"""Off-track series rebuilt from onsets and published undetectable sets; conformance counts."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from workbench.errors import ConfigError, LogFormatError
from workbench.evaluation import offtrack
from workbench.evaluation.conformance import conformance, conformance_rows


def test_runs_are_cut_before_the_next_onset():
    off = offtrack.off_track_series(12, [2, 5, 10], 4)
    assert np.flatnonzero(off).tolist() == [2, 3, 5, 6, 7, 8, 10, 11]
    assert np.flatnonzero(offtrack.off_track_series(6, [1, 3], 1)).tolist() == [1, 3]
    per_onset = offtrack.off_track_series(12, [2, 5, 10], [1, 2, 5])
    assert np.flatnonzero(per_onset).tolist() == [2, 5, 6, 10, 11]
    with pytest.raises(LogFormatError, match="outside"):
        offtrack.off_track_series(5, [7], 1)


def test_the_faithful_rule_on_runs_of_a_given_length():
    # fps 10, TTF 1: onset 40's window is frames 30..40 (inclusive). With the run of onset 25
    # lasting 10 frames (25..34) it holds 5 + 1 off-track frames (> 2): undetectable; with 2
    # frames (25, 26) only its own onset frame is off: detectable. Onset 5 starts too early.
    onsets = np.array([5, 25, 40])
    long = offtrack.faithful_undetectable(onsets, 10, 10, [1.0])
    short = offtrack.faithful_undetectable(onsets, 2, 10, [1.0])
    assert long.tolist() == [[True, False, True]]
    assert short.tolist() == [[True, False, False]]


def _published(rows: list[tuple[str, str, float, list[int]]]) -> pl.DataFrame:
    return pl.DataFrame(
        {
            "model": [r[0] for r in rows],
            "simulation": [r[1] for r in rows],
            "confidence": [0.95] * len(rows),
            "ttf": [r[2] for r in rows],
            "undetectable_ids": [r[3] for r in rows],
        }
    )


def test_published_sets_are_the_majority_of_the_tables():
    published = _published(
        [
            ("m1", "x/s", 1.0, [5, 40]),
            ("m2", "x/s", 1.0, [5, 40]),
            ("m3", "x/s", 1.0, [5]),
            ("m1", "x/s", 2.0, [5]),
            ("m2", "x/s", 2.0, [5, 40]),  # a tie: detectable
        ]
    )
    sets = offtrack.published_undetectable(published)
    assert sets == {("x/s", 1.0): frozenset({5, 40}), ("x/s", 2.0): frozenset({5})}


def test_single_runs_change_to_reproduce_the_published_sets():
    # published: onset 40 undetectable at TTF 1, 55 and 70 detectable. No single length fits
    # (the gaps before 40, 55 and 70 are equal): the run of onset 25 is lengthened, the others
    # keep the benchmark's length of 2 frames.
    onsets = np.array([5, 25, 40, 55, 70])
    sets = {("x/s", 1.0): frozenset({5, 40})}
    published = offtrack.PublishedSets.of("x/s", onsets, sets)
    assert all(published.disagreements(length, 10).sum() > 0 for length in range(1, 15))
    runs = offtrack.runs_matching(published, 2, 10)
    assert published.disagreements(runs, 10).sum() == 0
    assert runs[[0, 2, 3, 4]].tolist() == [2, 2, 2, 2] and runs[1] > 2


def test_a_simulation_without_published_sets_gets_the_length_fitted_to_the_others():
    # benchmark x: in a and b the run after the first onset must reach 8 frames into the next
    # window (onsets 20 apart at fps 10, TTF 1): shortest length with no disagreement
    onsets = {"x/a": [5, 25], "x/b": [5, 25], "x/c": [5, 25], "y/d": [5, 25]}
    sets = {("x/a", 1.0): frozenset({5, 25}), ("x/b", 1.0): frozenset({5, 25})}
    benchmarks = {n: n.split("/")[0] for n in onsets}
    rebuilt = offtrack.rebuild_runs(onsets, benchmarks, sets, fps=10)
    # window of 25 at TTF 1: frames 15..25; 25 itself is off; a run from 5 must reach frame 16
    assert rebuilt.fitted == {"x": 12}
    assert rebuilt.simulations["x/a"]["source"] == "published"
    assert rebuilt.simulations["x/c"] == {
        "source": "fitted",
        "run_frames": 12,
        "fitted_on": 2,
        "fitted_on_benchmark": "x",
    }
    assert rebuilt.simulations["y/d"]["fitted_on_benchmark"] == "all"
    # leave one out: a is fitted on b alone, never on its own sets
    fitted = offtrack.rebuild_runs(onsets, benchmarks, sets, fps=10, mode="fitted")
    assert fitted.simulations["x/a"]["fitted_on"] == 1
    assert fitted.runs["x/a"].tolist() == [12, 12]
    nothing = offtrack.rebuild_runs(onsets, benchmarks, {}, fps=10)
    assert {v["run_frames"] for v in nothing.simulations.values()} == {1}
    with pytest.raises(ConfigError, match="off-track mode"):
        offtrack.rebuild_runs(onsets, benchmarks, sets, fps=10, mode="longest")


def _conformance_case():
    published = pl.DataFrame(
        {
            "model": ["m"] * 2,
            "simulation": ["x/s", "x/t"],
            "confidence": [0.95] * 2,
            "ttf": [1.0] * 2,
            "threshold": [2.0] * 2,
            "detected": [1, 1],
            "undetected": [1, 0],
            "undetectable": [1, 1],
            "detected_ids": [[10], [10]],
            "undetected_ids": [[20], []],
            "undetectable_ids": [[30], [20]],
        }
    )
    # x/s: the same three outcomes; x/t: 20 missed here, published undetectable
    mine = pl.DataFrame(
        {
            "model": ["m"] * 5,
            "simulation": ["x/s"] * 3 + ["x/t"] * 2,
            "confidence": [0.95] * 5,
            "ttf": [1.0] * 5,
            "onset_frame": [10, 20, 30, 10, 20],
            "outcome": ["detected", "missed", "undetectable", "detected", "missed"],
        }
    )
    thresholds = pl.DataFrame(
        {"model": ["m"], "benchmark": ["x"], "confidence": [0.95], "threshold": [2.0 + 2e-9]}
    )
    return mine, thresholds, published


def test_conformance_counts_all_three_outcomes():
    mine, thresholds, published = _conformance_case()
    rows = conformance_rows(mine, published)
    assert rows["exact"].to_list() == [True, False]
    # x/t: recall here 1/2, published 1/1
    assert rows["recall_difference"].to_list() == pytest.approx([0.0, -0.5])
    table = conformance(mine, thresholds, published)
    per_model = table.filter(pl.col("confidence").is_null()).row(0, named=True)
    assert (per_model["n_rows"], per_model["n_exact"]) == (2, 1)
    assert per_model["exact_share"] == 0.5
    assert per_model["max_recall_difference"] == pytest.approx(0.5)
    # detected / missed as published: 10, 20 (x/s), 10 (x/t): all agree; 20 (x/t) does not
    assert (per_model["n_decided"], per_model["n_agree"]) == (3, 3)
    assert (per_model["n_all"], per_model["n_all_agree"]) == (5, 4)
    assert per_model["max_threshold_rel_error"] == pytest.approx(1e-9)
    assert table.filter(pl.col("confidence") == 0.95)["n_exact"].to_list() == [1]
