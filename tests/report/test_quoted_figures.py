"""scripts/quoted_figures.py: the figures README and docs/results quote, from the tables.

On the shared ICST 2024 traces the replication figures it prints must all be in README.md, so
that a change of the code that moves a quoted figure fails here.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.cli.main import app
from workbench.evaluation import EvaluationConfig
from workbench.io.tables import write_results
from workbench.pipeline.evaluate import run_protocols

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT / ".." / "shared" / "icst2024"


def _script():
    spec = importlib.util.spec_from_file_location(
        "quoted_figures", ROOT / "scripts" / "quoted_figures.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def replication(tmp_path_factory):
    if not (SHARED / "results" / "35_fps").is_dir():
        pytest.skip("shared/icst2024 not present")
    out = tmp_path_factory.mktemp("replication")
    result = CliRunner().invoke(
        app, ["replicate", "icst2024", str(SHARED), "--out", str(out), "--no-report", "-q"]
    )
    assert result.exit_code == 0, result.output
    return out, result.output


@pytest.mark.slow
def test_replicate_defaults_conform_to_the_published_tables(replication):
    out, printed = replication
    assert "6 models, 55 simulations" in printed
    assert "exact rows" in printed and "worst ΔRe" in printed
    assert "795/795" in printed  # every (simulation, TTF) row of every confidence level
    table = pl.read_parquet(out / "conformance.parquet")
    assert table["max_threshold_rel_error"].max() <= 1e-9
    per_model = table.filter(pl.col("confidence").is_null())
    assert per_model.height == 2 and per_model["exact_share"].min() >= 0.95


@pytest.mark.slow
def test_every_replication_figure_is_quoted_in_the_readme(replication, capsys):
    out, _ = replication
    code = _script().main(["--replication", str(out), "--check", str(ROOT / "README.md")])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "published (simulation, TTF) rows exactly" in printed.out


def _study(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    parts = [
        make_frames(
            "nominal-a",
            scores={"de5": nominal_scores(300), "selforacle": nominal_scores(300, 2)},
            role="nominal",
        )
    ]
    for name in ("ramp-fog-8ms-0m", "fixed-fog-0.5-lake", "grip-rain-1-10ms", "mutant-x-a"):
        scores = {"de5": rng.gamma(4, 1.0, 200), "selforacle": rng.gamma(4, 0.5, 200)}
        parts.append(make_frames(name, scores=scores, onsets=[60, 150]))
    config = EvaluationConfig(confidences=(0.95, 0.999), ttfs=(1.0, 2.0, 3.0))
    tables = run_protocols(pl.concat(parts), config, ("icst2024", "corrected"))
    write_results(tmp_path / "study", tables, {"command": "evaluate"})
    return tmp_path / "study"


def test_the_study_and_failsafe_figures_come_from_their_tables(tmp_path, capsys):
    script = _script()
    study = _study(tmp_path)
    lines = script.study_figures(study)
    assert lines[0].startswith("| icst2024 | de5 | ") and lines[0].count("|") == 7
    sets = [line.split(" | ")[0].lstrip("| ") for line in lines if " OOD | " in line]
    assert sets == ["ramped OOD", "fixed moderate OOD"]
    assert "| set | detectable | de5 | selforacle |" in lines
    # each set's row: detectable failures and, per scorer, those detected
    grip = next(line for line in lines if line.startswith("| grip | "))
    detectable, *found = (int(c) for c in grip.strip("| ").split(" | ")[1:])
    assert detectable == 2 and all(0 <= n <= detectable for n in found)
    assert any(line.startswith("| corrected | de5 | ") and line.count("|") == 5 for line in lines)
    wilcoxon = [line for line in lines if line.startswith("| Wilcoxon 0.999 | corrected")]
    assert wilcoxon and " | de5 vs selforacle | " in wilcoxon[0]
    assert any(line.startswith("| sign flip 0.999 | corrected") for line in lines)
    failsafe = tmp_path / "failsafe"
    failsafe.mkdir()
    pl.DataFrame(
        {
            "role": ["nominal", "anomalous", "anomalous"],
            "failures_without": [0, 8, 2],
            "failures_with": [0, 8, 1],
            "prevented": [0, 0, 1],
            "interventions": [0, 3, 1],
            "intervention_s": [0.0, 400.0, 12.5],
            "latency_ms_p50": [5.9, 6.1, 6.3],
            "latency_ms_p99": [8.9, 8.4, 9.9],
        }
    ).write_parquet(failsafe / "failsafe.parquet")
    assert script.failsafe_figures(failsafe, "slow") == [
        "slow, nominal: 1 runs, failures 0 without and 0 with, 0 prevented, 0 interventions,"
        " 0 s engaged, monitor latency 5.9 / 8.9 ms",
        "slow, anomalous: 2 runs, failures 10 without and 9 with, 1 prevented, 4 interventions,"
        " 412 s engaged, monitor latency 6.2 / 9.9 ms",
    ]
    study_json = tmp_path / "slow.json"
    summary = {
        "mode": "handover", "fallback": "expert", "calibration_method": "gamma",
        "confidence": 0.999, "prevented": 3, "failures_without": 4, "failures_with": 1,
        "caused": 0, "prevented_fraction": 0.75, "nominal_interventions": 1, "nominal_km": 2.0,
        "nominal_interventions_per_km": 0.5, "stranded": 0, "autonomy_ratio_anomalous": 0.25,
        "autonomy_ratio_nominal": 0.99, "alpha": 0.001, "held_out_nominal_windows": 100,
        "nominal_false_alarm_rate": 0.01,
        "lead_time_s": {"p10": 1.0, "p50": 2.05, "p90": 3.0, "unwarned": 0},
        "time_to_safe_s": {"p50": 1.025, "max": 2.0},
    }  # fmt: skip
    study_json.write_text(json.dumps({"summary": summary, "runs": []}))
    assert script.failsafe_json_figures(study_json) == [
        "| handover expert, privileged (ground truth) | gamma 0.999 | 4 | 1 | 3 (75 %) | 0 | 2.00"
        " | 1 (0.50) | 0.25 | 0.99"
        " | 0 | 1.00/2.05/3.00 (0) | 1.03/2.00 | 0.0100 (100) vs 0.001 |"  # N32: 2.05 was "2.0"
    ]
    text = tmp_path / "text.md"
    text.write_text(
        "Slow, nominal: 1 runs, failures 0 without and 0\nwith, 0 prevented, 0 interventions,"
        "  0 s engaged, monitor latency 5.9 / 8.9 ms. Slow, anomalous: 2 runs, ..."
    )
    code = script.main(["--failsafe", str(failsafe), "--check", str(text)])
    err = capsys.readouterr().err
    assert code == 1 and "slow, anomalous" in err and "slow, nominal" not in err


@pytest.mark.slow
def test_the_papers_rows_come_from_its_traces(replication):
    out, _ = replication
    lines = _script().paper_figures(out)
    # 6 models x 3 benchmarks x 2 protocols, the faithful protocol first
    assert len(lines) == 36
    assert lines[0].startswith("| icst2024 | icse20 | DE_10 | ")
    de5_ood = [line for line in lines if line.startswith("| icst2024 | ood | DE_5 | ")]
    # the published DE_5 detects every detectable moderate-OOD failure 1 s ahead
    assert de5_ood and de5_ood[0].split(" | ")[3] == "100 / 100 / 100"


def test_the_study_readme_quotes_every_figure_the_study_printed():
    """docs/results/figures.txt is what the study's tables gave (scripts/benchmark_study.py
    writes it); every line of it must stand in docs/results/README.md."""
    results = ROOT / "docs" / "results"
    lines = (results / "figures.txt").read_text().splitlines()
    assert len(lines) > 100
    assert _script().missing_from(lines, [results / "README.md"]) == []


def test_a_v3_study_gets_its_sensor_set_and_single_pass_methods(tmp_path):
    from tests.report.study_factories import study_frames, write_study

    script = _script()
    v3 = script.study_figures(
        write_study(tmp_path / "v3", study_frames(single_pass=True), bootstrap=0)
    )
    names = [name for _, name in script.STUDY_SETS]
    sets = [c for c in (line.split(" | ")[0].lstrip("| ") for line in v3) if c in names]
    assert sets == names and names[-1] == "camera, lens, road and timing faults"
    # the single-pass predictor is compared with the paper's methods; other seeds' labels are not
    pairs = {line.split(" | ")[2] for line in v3 if line.startswith("| Wilcoxon 0.999 | corrected")}
    assert {"de5 vs laplace", "de5 vs mcd_s32"} <= pairs
    assert not any("seed1" in pair for pair in pairs)
    # a v2 study has no sensor run: no row for the set
    v2 = script.study_figures(_study(tmp_path))
    assert not any("camera, lens" in line for line in v2)


def test_check_fails_on_a_method_called_a_predictor_without_the_verdict(tmp_path, capsys):
    from tests.report.study_factories import write_study

    script = _script()
    study = write_study(tmp_path / "study", bootstrap=100)
    figures = "\n".join(script.study_figures(study))
    text = tmp_path / "README.md"
    text.write_text(f"{figures}\n\n`de5` is a failure predictor. `mcd_s32` is not a predictor.\n")
    assert script.main(["--study", str(study), "--check", str(text)]) == 0
    capsys.readouterr()
    text.write_text(f"{figures}\n\nBoth `de5` and `mcd_s32` are failure predictors.\n")
    assert script.main(["--study", str(study), "--check", str(text)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("unsupported claim: ")
    assert "`mcd_s32` called a predictor, but ΔF3 0.00 pp" in err[0]
