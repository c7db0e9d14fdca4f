"""The package's runs per frame rate (15 fps calibration, bare simulation names), the batched
faithful undetectable rule and the off-track runs it rebuilds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.evaluation import offtrack
from workbench.evaluation.protocols.icst2024 import faithful_detection_windows
from workbench.io import icst2024, icst2024_published

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "icst2024"
NORMAL = "icse20/DAVE2-Track1-Normal"


@settings(max_examples=60, deadline=None)
@given(
    gaps=st.lists(st.integers(1, 40), min_size=1, max_size=8),
    lengths=st.lists(st.lists(st.integers(1, 30), min_size=8, max_size=8), min_size=1, max_size=4),
    fps=st.sampled_from([5, 10]),
)
def test_the_batched_rule_decides_each_row_as_the_sequential_one(gaps, lengths, fps):
    onsets = np.cumsum(gaps).astype(np.int64)
    runs = np.array([row[: onsets.size] for row in lengths], dtype=np.int64)
    ttfs = (1.0, 2.0, 3.0)
    batched = offtrack.undetectable_many(onsets, runs, fps, ttfs)
    for row, run in zip(batched, runs, strict=True):
        off = offtrack.off_track_series(int(onsets[-1]) + 1, onsets, run)
        for t, ttf in enumerate(ttfs):
            _, _, reason = faithful_detection_windows(off, onsets, fps, ttf)
            assert row[t].tolist() == [r is not None for r in reason]


def test_an_earlier_run_changes_where_onsets_are_closer_than_a_window():
    # fps 10. Published: 30 and 32 undetectable at TTF 1, 32 at TTF 2. TTF 1 windows are
    # [f - 10, f]: 30's holds 20..22 (a run of 3 from 20) and 30 itself; 32's window [22, 32]
    # holds 22, 30 and 32, so only a run of at least 3 frames from 20 explains both. The run
    # just before 32 (30's, cut at 31) cannot: run 20 must be the one changed.
    onsets = np.array([20, 30, 32])
    sets = {("x/s", 1.0): frozenset({30, 32}), ("x/s", 2.0): frozenset({32})}
    published = offtrack.PublishedSets.of("x/s", onsets, sets)
    runs = offtrack.runs_matching(published, 1, 10)
    assert runs.tolist() == [3, 1, 1]
    assert published.disagreements(runs, 10).sum() == 0


def test_costs_of_constant_lengths_are_those_of_each_length_alone():
    onsets = np.array([5, 25, 40, 55, 70])
    sets = {("x/s", 1.0): frozenset({5, 40}), ("x/s", 2.0): frozenset({5, 25})}
    published = offtrack.PublishedSets.of("x/s", onsets, sets)
    lengths = np.arange(1, 41)
    one_by_one = [
        published.disagreements(offtrack.clipped_runs(onsets, int(n)), 10).sum() for n in lengths
    ]
    assert published.costs(lengths, 10).tolist() == one_by_one


def test_bare_published_names_stand_for_the_one_simulation_they_end():
    known = [NORMAL, "icse20/DAVE2-Track1-Fog", "ood/xai-track1-fog-10", "a/twin", "b/twin"]
    names = ["DAVE2-Track1-Fog", "xai-track1-fog-10", "icse20/DAVE2-Track1-Fog", "twin", "nope"]
    assert icst2024.qualified_names(names, known) == {
        "DAVE2-Track1-Fog": "icse20/DAVE2-Track1-Fog",
        "xai-track1-fog-10": "ood/xai-track1-fog-10",
    }


def test_the_package_calibration_per_frame_rate():
    assert icst2024.calibration_for(35) == icst2024.CALIBRATION
    assert icst2024.calibration_for(15) == {b: (NORMAL,) for b in ("icse20", "ood", "mutants")}
    assert icst2024.calibration_for(20) == icst2024.CALIBRATION  # nothing published at 20 fps
    assert icst2024.calibration_for(15.5) == icst2024.CALIBRATION


def _miniature(root: Path, n: int = 200) -> Path:
    rng = np.random.default_rng(3)
    sims = [NORMAL, "gauss-journal-track1-nominal", "icse20/DAVE2-Track1-Fog", "ood/xai-rain-10"]
    for name in sims:
        path = root / "plots" / "uncertainty" / "DE" / name / "dave2-track1-DE_5.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        pl.DataFrame({"0": rng.gamma(4.0, 0.001, n)}).write_csv(path)
    pl.DataFrame(
        {
            "simulation": ["icse20/DAVE2-Track1-Fog", "ood/xai-rain-10"],
            "failure_onsets": ["[80]"] * 2,
        }
    ).write_csv(root / "failures.csv")
    return root


def _published_15_fps(folder: Path, threshold: float) -> Path:
    """A 15 fps table as the package writes it: bare simulation names, one threshold."""
    out = folder / "t95"
    out.mkdir(parents=True)
    columns = {
        "simulation_name": ["DAVE2-Track1-Fog", "xai-rain-10"],
        "ttm": [1, 1],
        "threshold": [threshold] * 2,
        "failures": [1, 1],
        "detected": [1, 1],
        "undetected": [0, 0],
        "undetectable": [0, 0],
        "FailureIDs": ["[80]"] * 2,
        "detected_failure_ids": ["[80]"] * 2,
        "undetected_failure_ids": ["[]"] * 2,
        "undetectable_failure_ids": ["[]"] * 2,
    }
    pl.DataFrame(columns).write_csv(out / "dave2-track1-DE_5.csv")
    return folder


def test_replicate_at_15_fps_calibrates_every_benchmark_on_the_icse20_nominal_run(tmp_path):
    from workbench.pipeline.replicate import ReplicateOptions, replicate_icst2024

    root = _miniature(tmp_path / "pkg")
    options = ReplicateOptions(fps=15, protocols=("icst2024",), confidences=(0.95,), ttfs=(1.0,))
    first = replicate_icst2024(root, tmp_path / "a", options)
    # the always_anomalous reference (one more model) has a rule threshold, not a fit
    models = pl.col("model") != "always_anomalous"
    th = first.tables["thresholds"].filter(models).sort("benchmark")
    assert th["benchmark"].to_list() == ["icse20", "ood"]
    assert th["nominal_simulations"].to_list() == [[NORMAL], [NORMAL]]
    assert th["threshold"].n_unique() == 1
    at_35 = replicate_icst2024(root, tmp_path / "b", ReplicateOptions(confidences=(0.95,)))
    ood_35 = at_35.tables["thresholds"].filter(models & (pl.col("benchmark") == "ood"))
    assert ood_35["nominal_simulations"][0].to_list() == ["gauss-journal-track1-nominal"]

    # the bare names of a published 15 fps table are matched to the simulations
    published = _published_15_fps(tmp_path / "published", th["threshold"][0])
    options = ReplicateOptions(
        fps=15, protocols=("icst2024",), confidences=(0.95,), ttfs=(1.0,), published=published
    )
    run = replicate_icst2024(root, tmp_path / "c", options)
    every_level = run.tables["conformance"].filter(pl.col("confidence").is_null())
    assert every_level["n_rows"].to_list() == [2]
    assert every_level["max_threshold_rel_error"].to_list() == [0.0]
    assert every_level["n_thresholds"].to_list() == [2]


@pytest.mark.skipif(not (SHARED / "plots").is_dir(), reason="shared/icst2024 not present")
def test_the_15_fps_thresholds_of_the_shared_traces(tmp_path):
    from workbench.pipeline.replicate import ReplicateOptions, replicate_icst2024

    options = ReplicateOptions(
        fps=15, protocols=("icst2024",), models=("dave2-track1-DE_5",), confidences=(0.99,)
    )
    run = replicate_icst2024(SHARED, tmp_path / "r", options)
    # the always_anomalous reference is one more model: its rule threshold and its failures
    model = pl.col("model") == "dave2-track1-DE_5"
    th = run.tables["thresholds"].filter(model)
    assert sorted(th["benchmark"]) == ["icse20", "mutants", "ood"]
    # the package's results/15_fps/t99/dave2-track1-DE_5.csv: one threshold for all 159 rows
    published = 0.0013066064768753672
    assert (abs(th["threshold"] - published) <= 1e-9 * published).all()
    # The faithful undetectable rule with 15-frame windows, one-frame off-track runs (no 15 fps
    # sets to rebuild them from here): the sets of two mutants that table publishes at every
    # TTF (35 fps windows give others: 2250 or 2270, 4050, 4300 and more for sigmoid_4_3)
    failures = run.tables["failures"].filter(model & (pl.col("outcome") == "undetectable"))
    for mutant, published_set in (
        ("udacity_add_weights_regularisation_mutated0_MP_l1_l2_3_2", [4050]),
        ("udacity_change_activation_function_mutated0_MP_sigmoid_4_3", [3207, 4310]),
    ):
        of_mutant = failures.filter(pl.col("simulation") == f"mutants/{mutant}")
        for ttf in (1.0, 2.0, 3.0):
            frames = of_mutant.filter(pl.col("ttf") == ttf)["onset_frame"].sort().to_list()
            assert frames == published_set, (mutant, ttf)


def test_published_cells_the_one_pass_typing_cannot_read_are_read_row_by_row(tmp_path):
    from workbench.errors import LogFormatError

    folder = _published_15_fps(tmp_path / "published", 0.5)
    path = folder / "t95" / "dave2-track1-DE_5.csv"
    fast = icst2024_published.read_published_results(folder)
    assert fast["failure_ids"].to_list() == [[80], [80]]
    assert fast["simulation"].to_list() == ["DAVE2-Track1-Fog", "xai-rain-10"]
    table = pl.read_csv(path, infer_schema=False)
    # a bare number for a one-failure list (the row path reads it as [80]); an empty cell
    table.with_columns(
        pl.Series("FailureIDs", ["80", "[80]"]), pl.Series("undetected_failure_ids", [None, "[]"])
    ).write_csv(path)
    slow = icst2024_published.read_published_results(folder)
    assert slow.equals(fast)
    table.with_columns(pl.Series("detected", ["one", "1"])).write_csv(path)
    with pytest.raises(LogFormatError, match=r"dave2-track1-DE_5\.csv: row 2: expected numbers"):
        icst2024_published.read_published_results(folder)


def test_conformance_counts_only_the_published_rows_of_the_levels_evaluated(tmp_path):
    from workbench.pipeline.replicate import ReplicateOptions, replicate_icst2024

    root = _miniature(tmp_path / "pkg")
    published = _published_15_fps(tmp_path / "published", 0.5)
    other = published / "t99"
    other.mkdir()
    (published / "t95" / "dave2-track1-DE_5.csv").rename(other / "dave2-track1-DE_5.csv")
    _published_15_fps(tmp_path / "again", 0.5)
    (tmp_path / "again" / "t95").rename(published / "t95")
    options = ReplicateOptions(
        fps=15, protocols=("icst2024",), confidences=(0.95,), ttfs=(1.0,), published=published
    )
    run = replicate_icst2024(root, tmp_path / "out", options)
    # the t99 rows are published, not evaluated here: they are not rows that disagree
    assert run.tables["conformance"]["n_rows"].to_list() == [2, 2]
