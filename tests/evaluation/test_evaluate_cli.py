"""`workbench evaluate`, `replicate icst2024` and `report` through the CLI, on real MCAP logs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
from typer.testing import CliRunner

from tests.evaluation.test_icst2024 import write_layout
from tests.factories import make_simulation, write_log
from workbench.cli.main import app
from workbench.evaluation import threshold_for
from workbench.evaluation.references import REFERENCE_NAMES
from workbench.io.tables import load_thresholds

runner = CliRunner()


def _logs(tmp_path: Path, *, with_b: bool = True, nominal: bool = True) -> list[Path]:
    rng = np.random.default_rng(1)
    paths = []
    if nominal:
        scores = {"a": rng.gamma(4, 0.25, 120)}
        if with_b:
            scores["b"] = rng.gamma(4, 0.5, 120)
        paths.append(
            write_log(
                tmp_path / "nom.mcap",
                make_simulation(
                    name="nom",
                    role="nominal",
                    n_frames=120,
                    fps=10,
                    scores=scores,
                    image_shape=(4, 4),
                ),
            )
        )
    for k in range(2):
        s = {"a": rng.gamma(4, 0.25, 100) + np.where(np.arange(100) > 55, 5.0, 0.0)}
        if with_b:
            s["b"] = rng.gamma(4, 0.5, 100)
        paths.append(
            write_log(
                tmp_path / f"anom{k}.mcap",
                make_simulation(
                    name=f"anom{k}",
                    n_frames=100,
                    fps=10,
                    onsets=[70],
                    off_track_frames=5,
                    scores=s,
                    image_shape=(4, 4),
                ),
            )
        )
    return paths


def test_evaluate_writes_every_table(tmp_path):
    logs = _logs(tmp_path)
    out = tmp_path / "res"
    result = runner.invoke(
        app,
        [
            "evaluate",
            *map(str, logs),
            "--out",
            str(out),
            "--protocol",
            "both",
            "--confidence",
            "0.9,0.99",
            "--ttf",
            "1,2",
            "-q",
        ],
    )
    assert result.exit_code == 0, result.output
    tables = ("frames", "windows", "thresholds", "failures", "summary", "comparisons", "auc")
    for name in (*tables, "alarms"):
        assert (out / f"{name}.parquet").is_file()
    run = json.loads((out / "run.json").read_text())
    assert run["protocols"] == ["icst2024", "corrected"] and len(run["inputs"]) == 3
    # the factory's logs carry a condition and a cross-track error: every reference is there
    assert run["references"] == {"evaluated": sorted(REFERENCE_NAMES), "left_out": []}
    assert run["warmup_s"] == {"seconds": 2.0, "excluded": False}
    th = load_thresholds(out)
    assert set(th["scorer"]) == {"a", "b", *REFERENCE_NAMES}
    assert set(th["protocol"]) == {"icst2024", "corrected"}
    assert threshold_for(th, "a", "bench", 0.99, protocol="workbench") > threshold_for(
        th, "a", "bench", 0.9, protocol="workbench"
    )
    failures = pl.read_parquet(out / "failures.parquet")
    # sims x (scorers + references) x levels x ttf x protocols
    assert failures.height == 2 * 5 * 2 * 2 * 2
    assert "best confidence" in result.output
    alarms = pl.read_parquet(out / "alarms.parquet")
    # (nominal + 2 anomalous runs) x 5 x 2 levels x 2 protocols
    assert alarms.height == 3 * 5 * 2 * 2
    assert set(alarms["kind"]) == {"method", "reference"}


def test_evaluate_without_references_and_with_the_warmup_excluded(tmp_path):
    logs = _logs(tmp_path)
    out = tmp_path / "res"
    args = ["evaluate", *map(str, logs), "--out", str(out), "--ttf", "1", "-q"]
    result = runner.invoke(app, [*args, "--no-references", "--warmup-s", "3", "--exclude-warmup"])
    assert result.exit_code == 0, result.output
    run = json.loads((out / "run.json").read_text())
    assert run["references"]["evaluated"] == []
    assert run["warmup_s"] == {"seconds": 3.0, "excluded": True}
    assert run["config"]["warmup_s"] == 3.0 and run["config"]["exclude_warmup"] is True
    assert set(pl.read_parquet(out / "summary.parquet")["kind"]) == {"method"}
    # the nominal run's 12 one-second windows less the 3 of the warm-up
    alarms = pl.read_parquet(out / "alarms.parquet").filter(pl.col("role") == "nominal")
    assert set(alarms["eligible_windows"]) == {9}
    bad = runner.invoke(app, [*args, "--warmup-s", "-1"])
    assert bad.exit_code != 0 and "warmup_s" in bad.output


def test_evaluate_report_flag_and_report_command(tmp_path):
    logs = _logs(tmp_path)
    out = tmp_path / "res"
    assert (
        runner.invoke(
            app, ["evaluate", *map(str, logs), "--out", str(out), "--report", "-q"]
        ).exit_code
        == 0
    )
    assert (out / "report.html").is_file()
    pl.DataFrame({"scorer": ["a", "b"], "ms_per_frame": [1.5, 3.0]}).write_parquet(
        out / "bench_scorers.parquet"
    )
    result = runner.invoke(
        app, ["report", str(out), "--out", str(tmp_path / "rep"), "--max-timelines", "1", "-q"]
    )
    assert result.exit_code == 0, result.output
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "data:image/png;base64," in html and "ms_per_frame" in html
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "Table I" in md and "Showing 1 of" in md
    assert (tmp_path / "rep" / "report_figures" / "f3_confidence.png").is_file()


def test_calibration_errors_are_clear(tmp_path):
    logs = _logs(tmp_path, nominal=False)
    result = runner.invoke(app, ["evaluate", *map(str, logs), "--out", str(tmp_path / "r")])
    assert result.exit_code == 1
    assert "has no nominal simulation" in result.output and "Traceback" not in result.output
    # a nominal run given as such by option calibrates
    ok = runner.invoke(
        app,
        ["evaluate", *map(str, logs), "--out", str(tmp_path / "r2"), "--nominal", "anom0", "-q"],
    )
    assert ok.exit_code == 0, ok.output


def test_log_without_the_scorer_channel(tmp_path):
    logs = _logs(tmp_path)
    bare = write_log(
        tmp_path / "bare.mcap",
        make_simulation(name="bare", n_frames=30, fps=10, onsets=[20], image_shape=(4, 4)),
    )
    result = runner.invoke(
        app, ["evaluate", *map(str, logs), str(bare), "--out", str(tmp_path / "r")]
    )
    assert result.exit_code == 1 and "no /uncertainty/<scorer> channel" in result.output
    # a log that has scorer 'a' but not 'b', beside logs with both
    only_a = write_log(
        tmp_path / "only_a.mcap",
        make_simulation(
            name="only_a",
            n_frames=60,
            fps=10,
            onsets=[40],
            scores={"a": np.ones(60)},
            image_shape=(4, 4),
        ),
    )
    result = runner.invoke(
        app, ["evaluate", *map(str, logs), str(only_a), "--out", str(tmp_path / "r3")]
    )
    assert result.exit_code == 1 and "only_a lacks 'b'" in result.output, result.output
    result = runner.invoke(
        app,
        ["evaluate", *map(str, logs), str(only_a), "--out", str(tmp_path / "r4"), "--scorer", "b"],
    )
    assert result.exit_code == 1 and "without the channel of scorer(s) b" in result.output, (
        result.output
    )
    assert (
        runner.invoke(
            app,
            [
                "evaluate",
                *map(str, logs),
                str(only_a),
                "--out",
                str(tmp_path / "r5"),
                "--scorer",
                "a",
                "-q",
            ],
        ).exit_code
        == 0
    )


def test_bad_options_are_usage_errors(tmp_path):
    logs = _logs(tmp_path)
    result = runner.invoke(
        app, ["evaluate", *map(str, logs), "--out", str(tmp_path / "r"), "--protocol", "nope"]
    )
    assert result.exit_code == 2 and "--protocol" in result.output
    result = runner.invoke(
        app, ["evaluate", *map(str, logs), "--out", str(tmp_path / "r"), "--confidence", "0.9,x"]
    )
    assert result.exit_code == 2


def test_replicate_cli_on_a_miniature_layout(tmp_path):
    root = write_layout(tmp_path / "pkg")
    out = tmp_path / "out"
    result = runner.invoke(
        app, ["replicate", "icst2024", str(root), "--out", str(out), "--confidence", "0.95", "-q"]
    )
    assert result.exit_code == 0, result.output
    assert "2 models" in result.output and (out / "report.html").is_file()
    assert "model" in load_thresholds(out).columns


# the package's column prefix -> the outcome of the failures table
_OUTCOMES = {"detected": "detected", "undetected": "missed", "undetectable": "undetectable"}


def _published_csv(failures: pl.DataFrame, thresholds: pl.DataFrame, out: Path) -> None:
    """The package's table layout (t95/<model>.csv) made from a faithful evaluation."""

    def id_list(ids: pl.Expr) -> pl.Expr:
        return pl.format("[{}]", ids.sort().cast(pl.String).str.join(", "))

    lists = [
        id_list(pl.col("onset_frame").filter(pl.col("outcome") == outcome)).alias(
            f"{prefix}_failure_ids"
        )
        for prefix, outcome in _OUTCOMES.items()
    ]
    counts = [
        (pl.col("outcome") == outcome).sum().alias(prefix) for prefix, outcome in _OUTCOMES.items()
    ]
    table = (
        failures.group_by("simulation", "benchmark", "ttf")
        .agg(
            id_list(pl.col("onset_frame")).alias("FailureIDs"),
            pl.len().alias("failures"),
            *counts,
            *lists,
        )
        .join(thresholds.select("benchmark", "threshold"), on="benchmark")
        .sort("simulation", "ttf")
        .with_columns(
            pl.col("simulation").str.replace("/", "\\", literal=True).alias("simulation_name"),
            pl.col("ttf").cast(pl.Int64).alias("ttm"),
        )
        .drop("simulation", "benchmark", "ttf")
    )
    (out / "t95").mkdir(parents=True)
    table.write_csv(out / "t95" / "dave2-track1-DE_5.csv")


def test_replicate_reads_published_tables_from_another_folder(tmp_path):
    root = write_layout(tmp_path / "pkg")
    first = tmp_path / "first"
    args = ["replicate", "icst2024", str(root), "--confidence", "0.95", "--no-report", "-q"]
    assert runner.invoke(app, [*args, "--out", str(first), "--protocol", "icst2024"]).exit_code == 0
    model = pl.col("model") == "dave2-track1-DE_5"
    failures = pl.read_parquet(first / "failures.parquet").filter(model)
    thresholds = pl.read_parquet(first / "thresholds.parquet").filter(model)
    _published_csv(failures, thresholds, tmp_path / "published")
    out = tmp_path / "out"
    result = runner.invoke(
        app, [*args, "--out", str(out), "--published", str(tmp_path / "published")]
    )
    assert result.exit_code == 0, result.output
    assert "exact rows" in result.output
    table = pl.read_parquet(out / "conformance.parquet").filter(pl.col("confidence").is_null())
    assert table.select("model", "n_rows", "n_exact").rows() == [("dave2-track1-DE_5", 6, 6)]
    run = json.loads((out / "run.json").read_text())
    assert {v["source"] for v in run["off_track"]["simulations"].values()} == {"published"}
    bad = runner.invoke(app, [*args, "--out", str(tmp_path / "bad"), "--off-track", "longest"])
    assert bad.exit_code == 2 and "--off-track" in bad.output
