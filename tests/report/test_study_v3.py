"""scripts/study_v3.py: its plan (which models, which scorers under which labels, which jobs
are skipped on a rerun), without training or recording anything."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from workbench.scoring import parse_scorer_spec

ROOT = Path(__file__).resolve().parents[2]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def study():
    _load("benchmark_study")
    return _load("study_v3")


@pytest.fixture()
def layout(study, tmp_path):
    layout = study.Layout(tmp_path / "v3", tmp_path / "docs")
    layout.training.mkdir(parents=True)
    (layout.training / "train-lake-normal-s0.mcap").write_bytes(b"")
    return layout


def _option(args, flag):
    return str(args[list(map(str, args)).index(flag) + 1])


def test_fifteen_member_seeds_make_three_disjoint_ensembles(study):
    seeds = [list(study.member_seeds(k)) for k in study.SEEDS]
    assert seeds == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9], [10, 11, 12, 13, 14]]


def test_model_jobs_train_every_member_the_driver_and_the_mc_dropout_models(study, layout):
    jobs = study.model_jobs(layout)
    members = [j for j in jobs if "members" in j.output.parts]
    assert sorted(int(_option(j.args, "--seed")) for j in members) == list(range(5, 15))
    assert all(_option(j.args, "--epochs") == "10" for j in members)
    driver = next(j for j in jobs if j.output == layout.driver)
    # the driver is trained like a member but with a seed that no ensemble has
    assert int(_option(driver.args, "--seed")) not in range(15)
    assert "--dropout" not in driver.args and _option(driver.args, "--epochs") == "10"
    mcd = [j for j in jobs if "--dropout" in j.args]
    rates = sorted(
        (float(_option(j.args, "--dropout")), int(_option(j.args, "--seed"))) for j in mcd
    )
    assert rates == [(0.05, 100), (0.05, 101), (0.05, 102), (0.1, 100), (0.2, 100)]
    assert all(_option(j.args, "--epochs") == "50" and _option(j.args, "--patience") == "5"
               for j in mcd)  # fmt: skip
    assert jobs[: len(mcd)] == mcd  # the longest first
    assert len({j.output for j in jobs}) == len(jobs)


def test_run_jobs_skips_the_jobs_whose_output_exists(study, layout, monkeypatch):
    ran = []
    commands = sys.modules["study_commands"]  # where run_jobs finds run
    monkeypatch.setattr(commands, "run", lambda args, log=None: ran.append(args))
    done, todo = layout.out / "a.safetensors", layout.out / "b.safetensors"
    done.write_bytes(b"x")
    study.run_jobs([study.Job(done, ("x",)), study.Job(todo, ("y",))], 2, layout.out / "log")
    assert ran == [("y",)]


def test_every_scorer_spec_parses_and_every_label_is_unique(study, layout):
    for variant in study.VARIANTS:
        specs = [parse_scorer_spec(s) for s in study.scorers(layout, variant)]
        labels = [s.label for s in specs]
        assert len(set(labels)) == len(labels), variant
    independent = {s.label: s for s in map(parse_scorer_spec, study.scorers(layout, "independent"))}
    # three seeds of every method but ThirdEye; seed 0 keeps the default labels
    for base in ("de5", "mcd_s8", "selforacle", "laplace", "feature_knn", "metamorphic"):
        assert {base, f"{base}_seed1", f"{base}_seed2"} <= independent.keys(), base
    assert independent["mcd_s32"].config.samples == 32
    assert independent["de5_seed2"].config.model == str(layout.ensemble(2))
    assert independent["mcd_s8_r0.2"].config.model == str(layout.mcd(0, 0.2))
    self_labels = {parse_scorer_spec(s).label for s in study.scorers(layout, "self")}
    assert self_labels == {"de5", "mcd_s32", "selforacle", "thirdeye"}


def test_only_the_independent_variant_names_a_driver(study, layout):
    independent = study.campaign_command(layout, "independent")
    assert _option(independent, "--driver") == str(layout.driver)
    assert "--driver" not in study.campaign_command(layout, "self")


def test_an_ensemble_is_assembled_from_members_trained_one_by_one(study, layout):
    for seed in study.member_seeds(1):
        path = layout.member(seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"weights %d" % seed)
        card = {"architecture": "dave2", "config": {"dropout_rate": 0.0}, "seed": seed,
                "val_loss": seed / 1000}  # fmt: skip
        path.with_suffix(".json").write_text(json.dumps(card))
    study.assemble_ensemble(layout, 1)
    folder = layout.ensemble(1)
    members = sorted(p.name for p in folder.glob("member_*.safetensors"))
    assert members == [f"member_0{i}.safetensors" for i in range(5)]
    assert (folder / "member_03.safetensors").read_bytes() == b"weights 8"
    summary = json.loads((folder / "ensemble.json").read_text())
    assert summary["seeds"] == [5, 6, 7, 8, 9] and summary["val_losses"][0] == 0.005


def test_the_random_arm_waits_for_the_monitors_share_and_then_matches_it(study, layout):
    first = study.failsafe_arms(None)
    assert first[0].name == "monitor-0.999" and first[0].nominal
    assert not any("random" in a.options for a in first)
    assert study.failsafe_share(layout) is None
    path = study.failsafe_json(layout, first[0])
    path.parent.mkdir(parents=True)
    path.write_text(
        json.dumps({"summary": {"anomalous_failure_free": {"handover_share": 0.61149}}})
    )
    share = study.failsafe_share(layout)
    assert share == 0.611
    random = [a for a in study.failsafe_arms(share) if "random" in a.options]
    assert len(random) == 1 and random[0].options[-1] == "0.611"
    # only the monitor's own arm drives the held-out nominal runs (two laps each)
    assert [a.name for a in study.failsafe_arms(share) if a.nominal] == ["monitor-0.999"]
    triggers = {a.options[a.options.index("--trigger") + 1] for a in study.failsafe_arms(share)
                if "--trigger" in a.options}  # fmt: skip
    assert triggers == {"random", "condition"}


def test_the_failsafe_campaign_v3_runs_are_runs_of_campaign_v3(study):
    from workbench.sim.campaign import load_campaign

    benchmark = {r.name: r for r in load_campaign(ROOT / "campaigns" / "benchmark-v3.toml")}
    failsafe = load_campaign(ROOT / study.FAILSAFE_CAMPAIGN)
    assert {r.benchmark for r in failsafe} == {study.FAILSAFE_BENCHMARK}
    anomalous = [r for r in failsafe if r.role == "anomalous"]
    assert anomalous and any(r.name.startswith("sensor-") for r in anomalous)
    for r in anomalous:
        assert r.episode == benchmark[r.name].episode, r.name
    assert all(r.name.startswith("heldout-") for r in failsafe if r.role == "nominal")


def test_seed_counts_group_labels_by_method_and_count_mc_dropout_at_its_seeded_setting():
    record = _load("study_v3_record")
    labels = ["de5", "de5_seed1", "de5_seed2", "de2", "mcd_s32", "mcd_s8", "mcd_s8_seed1",
              "mcd_s8_seed2", "mcd_s8_r0.1", "thirdeye", "selforacle_seed2"]  # fmt: skip
    counts = record.seed_counts(labels)
    assert counts["de5"] == 3 and counts["de2"] == 1 and counts["thirdeye"] == 1
    assert counts["mcd_s8"] == 3 and counts["mcd_s32"] == 1 and counts["mcd"] == 3
    assert counts["mcd_s8_r0.1"] == 1 and counts["selforacle"] == 1
    assert record.method_of("feature_knn_seed12") == "feature_knn"


def test_ray_runs_the_campaign_and_the_scoring_when_asked(study, layout, monkeypatch):
    assert study.executor_options("processes", 2) == ["--executor", "processes", "--jobs", "2"]
    assert study.campaign_command(layout, "self")[-3:] == ["--executor", "local", "--quiet"]
    monkeypatch.setitem(study.EXECUTION, "executor", "ray")
    monkeypatch.setitem(study.EXECUTION, "address", "ray://head:10001")
    assert study.executor_options("processes", 2) == [
        "--executor", "ray", "--address", "ray://head:10001",
    ]  # fmt: skip
    assert "ray" in study.campaign_command(layout, "independent")
