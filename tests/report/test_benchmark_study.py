"""scripts/benchmark_study.py: its plan (stages, fail-safe arms, work split) and the
docs/results/study.json it writes, on tiny synthetic logs."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from tests.factories import make_simulation, write_log
from workbench.pipeline.score import ScoreOptions, score_logs
from workbench.scoring import parse_scorer_spec

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location(
        "benchmark_study", ROOT / "scripts" / "benchmark_study.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["benchmark_study"] = module
    spec.loader.exec_module(module)
    return module


def test_split_deals_every_item_once(study):
    items = list(range(7))
    parts = study.split(items, 3)
    assert parts == [[0, 3, 6], [1, 4], [2, 5]]
    assert study.split(items[:1], 4) == [[0]]
    assert study.split(items, 1) == [items]


def test_failsafe_arms_cover_every_mode_and_both_calibrations(study):
    arms = {(a.mode, a.fallback, a.method) for a in study.FAILSAFE_ARMS}
    for method in ("gamma", "conformal"):
        assert {
            ("handover", "expert", method),
            ("handover", "lanekeeper", method),
            ("slow", None, method),
            ("stop", None, method),
        } <= arms
    names = [a.name for a in study.FAILSAFE_ARMS]
    assert len(set(names)) == len(names)  # one folder and JSON file per arm
    handover = next(a for a in study.FAILSAFE_ARMS if a.fallback == "lanekeeper")
    assert handover.options()[:4] == ["--failsafe", "handover", "--fallback", "lanekeeper"]


def test_main_scorers_are_the_papers_settings(study):
    specs = [parse_scorer_spec(s) for s in study.main_scorers(Path("m.safetensors"))]
    by_name = {s.name: s for s in specs}
    assert by_name["mc_dropout"].config.samples == 32
    assert by_name["thirdeye"].config.smooth_samples == 20
    assert by_name["selforacle"].config.model == "m.safetensors"


def test_stage_times_add_up_over_invocations(study, tmp_path):
    layout = study.Layout(tmp_path / "out", tmp_path / "docs")
    study.record_stage(layout, "score", 10.0)
    study.record_stage(layout, "score", 2.5)
    stages = json.loads(layout.stages.read_text())
    assert stages["score"] == {"wall_s": 12.5, "invocations": 2}


def test_study_record(study, tmp_path):
    layout = study.Layout(tmp_path / "out", tmp_path / "docs")
    logs = [
        write_log(layout.campaign.parent / "benchmark" / f"{name}.mcap",
                  make_simulation(name=name, role=role, onsets=onsets, n_frames=40,
                                  episode_record=True))
        for name, role, onsets in (
            ("nominal-a", "nominal", ()), ("ramp-b", "anomalous", (10, 30)),
            ("grip-c", "anomalous", (20,)),
        )
    ]  # fmt: skip
    spec = parse_scorer_spec("deep_ensemble:members=2")
    score_logs(logs, [spec], ScoreOptions(out_dir=layout.scored))
    layout.results.mkdir(parents=True)
    config = {"confidences": [0.999], "ttfs": [1.0], "aggregation": "max"}
    (layout.results / "run.json").write_text(json.dumps({"config": config}))
    layout.failsafe.mkdir(parents=True)
    arm = study.FAILSAFE_ARMS[0]
    layout.failsafe_json(arm).write_text(
        json.dumps({"summary": {"mode": arm.mode, "prevented": 2}, "runs": []})
    )
    study.record_stage(layout, "score", 3.0)
    record = study.study_record(layout, jobs=2)
    assert record["runs"] == 3
    assert record["failures"] == 3 and record["frames"] == 120
    assert record["sets"] == {
        "grip": {"runs": 1, "failures": 1, "frames": 40},
        "nominal": {"runs": 1, "failures": 0, "frames": 40},
        "ramp": {"runs": 1, "failures": 2, "frames": 40},
    }
    assert record["campaign"]["file"] == "campaigns/benchmark.toml"
    assert len(record["campaign"]["sha256"]) == 64
    de2 = record["scorers"]["de2"]
    assert de2["name"] == "deep_ensemble" and de2["members"] == 2
    assert record["protocols"] == ["icst2024", "corrected"]
    assert record["protocol_aliases"] == {"workbench": "corrected"}
    assert record["evaluation"] == config
    assert record["failsafe"] == [{"arm": arm.name, "mode": arm.mode, "prevented": 2}]
    assert record["stages"]["score"] == {"wall_s": 3.0, "invocations": 1, "frames_per_s": 40.0}
    assert record["jobs"] == 2
