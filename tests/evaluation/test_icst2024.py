"""The replication-package reader, `replicate icst2024`, and conformance with the published
results."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from workbench.errors import LogFormatError
from workbench.evaluation import EvaluationConfig, evaluate_frames, offtrack
from workbench.evaluation.conformance import conformance
from workbench.io import icst2024, icst2024_published

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "icst2024"
PUBLISHED_MODELS = ("dave2-track1-DE_5", "dave2-p10-track1-mcd_5_S32")


def write_layout(root: Path, *, failures_csv: bool = True, n: int = 140) -> Path:
    """A miniature replication package: two methods, icse20 + ood, both nominal runs."""
    rng = np.random.default_rng(0)
    sims = {
        "icse20/DAVE2-Track1-Normal": None,
        "gauss-journal-track1-nominal": None,
        "icse20/DAVE2-Track1-Fog": [40, 90],
        "ood/xai-track1-rain-10": [70],
    }
    for method, model in (("DE", "dave2-track1-DE_5"), ("MC", "dave2-p10-track1-mcd_5_S32")):
        for name in sims:
            path = root / "plots" / "uncertainty" / method / name / f"{model}.csv"
            path.parent.mkdir(parents=True, exist_ok=True)
            pl.DataFrame({"0": rng.gamma(4.0, 0.001, n)}).write_csv(path)
    if failures_csv:
        rows = [
            {"simulation": k, "failure_onsets": str(v)} for k, v in sims.items() if v is not None
        ]
        pl.DataFrame(rows).write_csv(root / "failures.csv")
    else:
        out = root / "results" / "35_fps" / "t95"
        out.mkdir(parents=True)
        pl.DataFrame(
            {
                "model": ["dave2-track1-DE_5"] * 2,
                "simulation_name": ["icse20\\DAVE2-Track1-Fog", "ood\\xai-track1-rain-10"],
                "FailureIDs": ["[40, 90]", "[70]"],
            }
        ).write_csv(out / "dave2-track1-DE_5.csv")
    return root


def test_layout_reader(tmp_path):
    root = write_layout(tmp_path)
    files = icst2024.find_score_files(root)
    assert set(files["model"]) == {"dave2-track1-DE_5", "dave2-p10-track1-mcd_5_S32"}
    assert "gauss-journal-track1-nominal" in files["simulation"].to_list()
    assert icst2024.read_failures(root)["icse20/DAVE2-Track1-Fog"] == [40, 90]
    frames = icst2024.frame_table(
        files.filter(pl.col("model") == "dave2-track1-DE_5"), icst2024.read_failures(root), fps=35
    )
    assert frames.filter(pl.col("role") == "nominal")[
        "simulation"
    ].unique().sort().to_list() == sorted(icst2024.NOMINAL_SIMULATIONS)
    assert frames.filter(pl.col("off_track"))["frame"].to_list() == [40, 90, 70]
    assert frames["t_ns"][35] == 1_000_000_000


def test_score_files_read_together_as_one_by_one_and_a_bad_one_named(tmp_path):
    root = write_layout(tmp_path, n=120)
    files = icst2024.find_score_files(root)
    paths = files["path"].to_list()
    together = icst2024.read_scores_many(paths)
    assert [a.tolist() for a in together] == [icst2024.read_scores(p).tolist() for p in paths]
    assert [a.size for a in together] == [120] * len(paths)
    bad = Path(paths[3])
    good = bad.read_text()
    bad.write_text("0\n0.5\nnot a number\n")
    with pytest.raises(LogFormatError, match=rf"{bad.name}: expected a CSV with a numeric"):
        icst2024.read_scores_many(paths)
    bad.write_text(good)
    # the files of two methods do not make one frame table (one score column)
    with pytest.raises(LogFormatError, match="score files of several methods"):
        icst2024.frame_table(files, icst2024.read_failures(root), fps=35)


def test_failures_from_the_results_csvs_when_failures_csv_is_absent(tmp_path):
    root = write_layout(tmp_path, failures_csv=False)
    assert icst2024.read_failures(root) == {
        "icse20/DAVE2-Track1-Fog": [40, 90],
        "ood/xai-track1-rain-10": [70],
    }
    with pytest.raises(LogFormatError, match="plots/uncertainty"):
        icst2024.find_score_files(tmp_path / "nothing")


def test_replicate_on_a_miniature_layout(tmp_path):
    from workbench.pipeline.replicate import ReplicateOptions, replicate_icst2024

    root = write_layout(tmp_path / "pkg")
    run = replicate_icst2024(root, tmp_path / "out", ReplicateOptions(confidences=(0.95, 0.99)))
    assert sorted(run.models) == ["dave2-p10-track1-mcd_5_S32", "dave2-track1-DE_5"]
    th = run.tables["thresholds"]
    assert set(th["protocol"]) == {"icst2024", "corrected"}
    # 2 benchmarks x 2 levels, for both models and the reference always_anomalous
    assert th.group_by("model", "protocol").len()["len"].to_list() == [4] * 6
    assert {"model", "scorer"} <= set(run.tables["failures"].columns)
    assert set(run.tables["comparisons"]["method_a"]) == {
        "always_anomalous",
        "dave2-p10-track1-mcd_5_S32",
    }
    kinds = run.tables["comparisons"].select("method_a", "kind").unique()
    assert dict(kinds.iter_rows()) == {
        "always_anomalous": "reference",
        "dave2-p10-track1-mcd_5_S32": "method",
    }
    # the reference detects every detectable failure, whichever model's frames it reads
    reference = run.tables["failures"].filter(pl.col("model") == "always_anomalous")
    assert reference.height and set(reference["outcome"]) <= {"detected", "undetectable"}
    assert set(run.tables["summary"].filter(pl.col("model") == "always_anomalous")["kind"]) == {
        "reference"
    }
    assert (tmp_path / "out" / "run.json").is_file()


@pytest.mark.skipif(
    not (SHARED / "results" / "35_fps").is_dir(), reason="shared/icst2024 not present"
)
def test_conformance_with_the_published_35_fps_results():
    from workbench.pipeline.replicate import ReplicateOptions, rebuilt_off_track

    files = icst2024.find_score_files(SHARED)
    onsets = icst2024.read_failures(SHARED)
    published = icst2024_published.read_published_results(
        icst2024_published.published_folder(SHARED)
    )
    runs = rebuilt_off_track(onsets, published, ReplicateOptions())
    assert all(v["unmatched"] == 0 for v in runs.simulations.values())

    def off_track(name, n):
        return offtrack.off_track_series(n, onsets[name], runs.runs[name])

    config = EvaluationConfig(protocol="icst2024", fps=35, calibration=icst2024.CALIBRATION)
    failures, thresholds = [], []
    for model in PUBLISHED_MODELS:
        mine = files.filter(pl.col("model") == model)
        frames = icst2024.frame_table(mine, onsets, fps=35, off_track=off_track)
        result = evaluate_frames(frames, config, compare=False)
        failures.append(result.failures.with_columns(pl.lit(model).alias("model")))
        thresholds.append(result.thresholds.with_columns(pl.lit(model).alias("model")))
    table = conformance(pl.concat(failures), pl.concat(thresholds), published)
    per_level = table.filter(pl.col("confidence").is_not_null())
    assert per_level.height == len(PUBLISHED_MODELS) * 5  # every confidence level of both models
    assert (per_level["n_thresholds"] == 3).all()  # icse20, mutants, ood
    assert table["max_threshold_rel_error"].max() <= 1e-9
    per_model = table.filter(pl.col("confidence").is_null())
    assert per_model["n_rows"].to_list() == [5 * 159] * 2
    assert per_model["exact_share"].min() >= 0.95
    assert per_model["max_recall_difference"].max() <= 0.1


def test_replicate_skips_models_it_cannot_read_and_says_why(tmp_path):
    from workbench.pipeline.replicate import ReplicateOptions, replicate_icst2024

    root = write_layout(tmp_path / "pkg")
    odd = root / "plots" / "uncertainty" / "DE" / "icse20" / "DAVE2-Track1-Fog" / "DE_top_10.csv"
    pl.DataFrame({"loss": [1.0, 2.0]}).write_csv(odd)
    (
        root / "plots" / "uncertainty" / "DE" / "icse20" / "DAVE2-Track1-Fog" / "plot.png"
    ).write_bytes(b"png")
    run = replicate_icst2024(
        root, tmp_path / "out", ReplicateOptions(confidences=(0.95,), protocols=("workbench",))
    )
    assert "DE_top_10" not in run.models and len(run.models) == 2
    assert any(note.startswith("DE_top_10: no nominal run") for note in run.skipped)


def test_a_model_without_a_calibration_run_keeps_the_benchmarks_it_can_calibrate(tmp_path):
    root = write_layout(tmp_path / "pkg")
    for path in (root / "plots" / "uncertainty").rglob("DAVE2-Track1-Normal/*.csv"):
        path.unlink()
    files = icst2024.find_score_files(root)
    onsets = icst2024.read_failures(root)
    model = "dave2-track1-DE_5"
    prepared = icst2024.model_frames(files, onsets, model, fps=35)
    assert prepared.calibration == {"ood": ("gauss-journal-track1-nominal",)}
    assert prepared.notes == [f"{model}: benchmark(s) icse20 left out (no calibration run)"]
    assert set(prepared.frames["simulation"]) == {
        "gauss-journal-track1-nominal",
        "ood/xai-track1-rain-10",
    }
    only_icse20 = files.filter(pl.col("benchmark") == "icse20")
    skipped = icst2024.model_frames(only_icse20, onsets, model, fps=35)
    assert skipped.frames is None and skipped.notes[0].startswith(f"{model}: no nominal run")


def test_a_published_table_without_the_package_columns_is_named(tmp_path):
    folder = tmp_path / "t95"
    folder.mkdir()
    pl.DataFrame({"simulation_name": ["a\\b"], "ttm": [1]}).write_csv(folder / "m.csv")
    with pytest.raises(LogFormatError, match=r"m\.csv: expected the published columns"):
        icst2024_published.read_published_results(tmp_path)
    assert icst2024_published.read_published_results(tmp_path / "absent").height == 0


def test_replicate_says_when_the_published_folder_holds_no_table(tmp_path):
    from workbench.errors import SettingError
    from workbench.pipeline.replicate import ReplicateOptions, replicate_icst2024

    root = write_layout(tmp_path / "pkg")
    options = ReplicateOptions(confidences=(0.95,), published=tmp_path / "empty")
    with pytest.raises(SettingError, match="published .*empty: no published table"):
        replicate_icst2024(root, tmp_path / "out", options)
