"""`build_monitor`: a real scorer with the threshold an evaluation folder holds for its label."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from workbench.errors import CalibrationError
from workbench.io.tables import write_results
from workbench.models.checkpoints import save_checkpoint
from workbench.models.dave2 import Dave2, Dave2Config
from workbench.monitoring.build import build_monitor


def _thresholds(tmp_path, rows):
    base = {"shape": 2.0, "scale": 0.1, "n_windows": 30, "aggregation": "max"}
    table = pl.DataFrame([{**base, **r} for r in rows])
    write_results(tmp_path / "results", {"thresholds": table}, {"protocol": "workbench"})
    return tmp_path / "results"


def _zero_thresholds(tmp_path):
    """Thresholds 0 (always in alarm) for 'mon' at the engage and the default release levels,
    by both methods."""
    rows = [
        {
            "scorer": "mon",
            "benchmark": "ood",
            "confidence": confidence,
            "threshold": 0.0,
            "protocol": "workbench",
            "conformal_threshold": 0.0,
        }
        for confidence in (0.95, 0.999)
    ]
    return _thresholds(tmp_path, rows)


@pytest.fixture
def mcd_model(tmp_path):
    import torch

    torch.manual_seed(0)
    model = Dave2(Dave2Config(dropout_rate=0.2))
    return save_checkpoint(
        model, tmp_path / "mcd", {"architecture": "dave2", "config": model.config.to_dict()}
    )


def test_monitor_gets_the_threshold_of_its_label_protocol_and_confidence(tmp_path, mcd_model):
    results = _thresholds(
        tmp_path,
        [
            {
                "scorer": "mon",
                "benchmark": "ood",
                "confidence": 0.999,
                "threshold": 0.5,
                "protocol": "workbench",
            },
            {
                "scorer": "mon",
                "benchmark": "ood",
                "confidence": 0.999,
                "threshold": 9.0,
                "protocol": "icst2024",
            },
            {
                "scorer": "mon",
                "benchmark": "ood",
                "confidence": 0.99,
                "threshold": 0.2,
                "protocol": "workbench",
            },
        ],
    )
    monitor = build_monitor(
        f"mc_dropout:model={mcd_model},samples=4,label=mon", results, 0.999, failsafe="slow"
    )
    assert monitor.config.threshold == 0.5 and monitor.label == "mon"
    assert (
        monitor.config.failsafe.mode == "slow" and monitor.config.calibration["benchmark"] == "ood"
    )
    frame = np.zeros((1, 160, 320, 3), np.uint8)
    assert monitor.scorer.score(frame)[monitor.scorer.outputs[0]].score.shape == (1,)


def test_ambiguous_or_missing_calibration_is_a_clear_error(tmp_path, mcd_model):
    results = _thresholds(
        tmp_path,
        [
            {
                "scorer": "mon",
                "benchmark": "ood",
                "confidence": 0.999,
                "threshold": 0.5,
                "protocol": "workbench",
            },
            {
                "scorer": "mon",
                "benchmark": "icse20",
                "confidence": 0.999,
                "threshold": 0.6,
                "protocol": "workbench",
            },
        ],
    )
    spec = f"mc_dropout:model={mcd_model},samples=4,label=mon"
    with pytest.raises(
        CalibrationError,
        match="benchmarks \\['icse20', 'ood'\\]; choose one with --calibration-benchmark",
    ):
        build_monitor(spec, results, 0.999)
    assert build_monitor(spec, results, 0.999, benchmark="icse20").config.threshold == 0.6
    with pytest.raises(
        CalibrationError, match="no threshold for scorer 'mon', benchmark 'ood', confidence 0.95"
    ):
        build_monitor(spec, results, 0.95, benchmark="ood")


def test_simulate_cli_with_monitor_writes_score_threshold_and_alarm(tmp_path, mcd_model):
    from typer.testing import CliRunner

    from workbench.cli.main import app
    from workbench.io import read_frame_table

    results = _zero_thresholds(tmp_path)
    out = tmp_path / "run.mcap"
    args = ["simulate", "--duration", "1.5", "--condition", "fog:0.5", "--out", str(out), "--quiet"]
    monitor = [
        "--monitor",
        f"mc_dropout:model={mcd_model},samples=4,label=mon",
        "--calibration",
        str(results),
    ]
    result = CliRunner().invoke(app, args + monitor + ["--failsafe", "stop"])
    assert result.exit_code == 0, result.output
    assert (
        "monitor mon: threshold 0 (confidence 0.999)" in result.output
        and "latency p50" in result.output
    )
    df = read_frame_table(out).df
    assert df.height == 30 and (df["score:mon:threshold"] == 0.0).all()
    assert df["score:mon:alarm"].to_list() == (df["score:mon"] > 0).to_list()
    missing = CliRunner().invoke(app, args + ["--monitor", "mc_dropout"])
    assert missing.exit_code == 2 and "--calibration" in missing.output


def test_study_failsafe_cli_runs_a_campaign_with_and_without(tmp_path, mcd_model):
    from typer.testing import CliRunner

    from workbench.cli.main import app

    results = _zero_thresholds(tmp_path)
    campaign = tmp_path / "c.toml"
    campaign.write_text(
        'duration_s = 1.5\n[[runs]]\nname = "a-{condition}"\ncondition = ["nominal", "fog:0.5"]\n'
    )
    out = tmp_path / "study"
    args = [
        "study",
        "failsafe",
        "--campaign",
        str(campaign),
        "--monitor",
        f"mc_dropout:model={mcd_model},samples=4,label=mon",
    ]
    result = CliRunner().invoke(
        app, args + ["--calibration", str(results), "--out", str(out), "--only", "fog", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    assert "threshold 0 (mon, gamma)" in result.output and "prevented 0 of 0" in result.output
    assert sorted(p.name for p in (out / "failsafe").iterdir()) == [
        "a-fog-0.5.json",
        "a-fog-0.5.mcap",
    ]
    # the worst run's pair of logs, as a command to look at them side by side
    base, acted = out / "baseline" / "a-fog-0.5.mcap", out / "failsafe" / "a-fog-0.5.mcap"
    assert "worst run: a-fog-0.5" in result.output
    assert f"workbench view {base} {acted} --pair" in result.output.replace("\n", "")
    assert base.is_file() and acted.is_file()
    none = CliRunner().invoke(
        app, args + ["--calibration", str(results), "--out", str(out), "--only", "snow"]
    )
    assert none.exit_code == 2 and "no run matches --only snow" in none.output


def test_monitor_options_check_what_goes_together_and_build_fresh_monitors(tmp_path, mcd_model):
    from workbench.errors import SettingError
    from workbench.monitoring.build import MonitorOptions

    assert not MonitorOptions().enabled
    with pytest.raises(SettingError, match="scorer needs calibration"):
        MonitorOptions("mc_dropout")
    for lonely in ({"calibration": tmp_path}, {"failsafe": "slow"}):
        with pytest.raises(SettingError, match="go with scorer SCORER"):
            MonitorOptions(**lonely)
    results = _thresholds(
        tmp_path,
        [
            {
                "scorer": "mon",
                "benchmark": "ood",
                "confidence": 0.99,
                "threshold": 0.3,
                "protocol": "workbench",
            }
        ],
    )
    options = MonitorOptions(
        f"mc_dropout:model={mcd_model},samples=4,label=mon",
        results,
        0.99,
        failsafe="stop",
        quiet_s=1.0,
    )
    first, second = options.build(), options.build()
    assert first is not second and first.config.threshold == second.config.threshold == 0.3
    assert first.config.failsafe.mode == "stop" and first.config.failsafe.quiet_s == 1.0


def test_study_failsafe_json_prints_one_object_with_summary_and_runs(tmp_path, mcd_model):
    import json

    from typer.testing import CliRunner

    from workbench.cli.main import app

    results = _zero_thresholds(tmp_path)
    campaign = tmp_path / "c.toml"
    campaign.write_text(
        'duration_s = 1.5\n[[runs]]\nname = "a-{condition}"\ncondition = ["nominal", "fog:0.5"]\n'
    )
    args = [
        "study", "failsafe", "--campaign", str(campaign), "--calibration", str(results),
        "--monitor", f"mc_dropout:model={mcd_model},samples=4,label=mon", "--out",
        str(tmp_path / "study"), "--failsafe", "handover", "--fallback", "lanekeeper",
        "--calibration-method", "conformal", "--json", "--quiet",
    ]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)  # exactly one JSON object, nothing else on stdout
    assert set(payload) == {"summary", "runs"}
    summary_keys = {
        "failures_without", "failures_with", "prevented", "caused", "prevented_fraction",
        "nominal_km", "nominal_interventions", "nominal_interventions_per_km",
        "autonomy_ratio_anomalous", "autonomy_ratio_nominal", "stranded", "lead_time_s",
        "time_to_safe_s", "alpha", "nominal_false_alarm_rate", "mode", "fallback",
        "calibration_method",
    }  # fmt: skip
    summary = payload["summary"]
    assert summary_keys <= set(summary)
    assert {"p10", "p50", "p90", "n", "unwarned"} <= set(summary["lead_time_s"])
    assert (summary["mode"], summary["fallback"]) == ("handover", "lanekeeper")
    assert summary["calibration_method"] == "conformal"
    assert summary["alpha"] == pytest.approx(0.001)
    run_keys = {
        "simulation", "role", "mode", "failures_without", "failures_with", "prevented",
        "caused", "interventions", "distance_m", "autonomy_ratio", "stranded", "lead_time_s",
    }  # fmt: skip
    assert [r["simulation"] for r in payload["runs"]] == ["a-nominal", "a-fog-0.5"]
    assert all(run_keys <= set(r) and r["mode"] == "handover" for r in payload["runs"])
    # the threshold 0 alarms at once: the lanekeeper drove all of both runs
    assert summary["nominal_interventions"] == 1 and summary["autonomy_ratio_nominal"] == 0.0


def test_study_failsafe_json_has_the_cost_keys_for_every_trigger(tmp_path, mcd_model):
    import json

    from typer.testing import CliRunner

    from workbench.cli.main import app

    results = _zero_thresholds(tmp_path)
    campaign = tmp_path / "c.toml"
    campaign.write_text(
        'duration_s = 1.5\n[[runs]]\nname = "a-{condition}"\n'
        'condition = ["nominal", "fog:0.5", "fog:0.8"]\n'
    )
    base = [
        "study", "failsafe", "--campaign", str(campaign), "--calibration", str(results),
        "--monitor", f"mc_dropout:model={mcd_model},samples=2,label=mon", "--failsafe",
        "handover", "--baseline", str(tmp_path / "baseline"), "--json", "--quiet",
    ]  # fmt: skip
    group_keys = {
        "runs", "km", "interventions", "interventions_per_km", "handover_s", "handover_share",
        "added_time_share", "autonomy_ratio",
    }  # fmt: skip
    runner = CliRunner()
    for trigger, extra in (
        ("monitor", []),
        ("condition", []),
        ("random", ["--handover-share", "0.5"]),
    ):
        out = ["--out", str(tmp_path / trigger), "--trigger", trigger, *extra]
        result = runner.invoke(app, [*base, *out])
        assert result.exit_code == 0, result.output
        payload = json.loads(result.stdout)
        summary, runs = payload["summary"], payload["runs"]
        assert summary["trigger"] == trigger and summary["fallback"] == "lanekeeper"
        for group in ("anomalous_failing", "anomalous_failure_free"):
            assert set(summary[group]) == group_keys
        assert {"alarm_on_from_start", "no_alarm_at_onset"} <= set(summary["alarm_to_failure_s"])
        assert summary["nominal_km"] > 0 and "lead_time_s" in summary  # the nominal keys stay
        free = [r for r in runs if r["role"] == "anomalous" and r["failures_without"] == 0]
        share = sum(r["intervention_s"] for r in free) / sum(r["duration_s"] for r in free)
        assert summary["anomalous_failure_free"]["handover_share"] == pytest.approx(share)
        assert all(
            {"duration_s", "baseline_duration_s", "alarm_to_failure_s"} <= set(r) for r in runs
        )
        if trigger == "condition":
            # threshold 0 alarms at the first frame: the median of 0.5 and 0.8
            assert summary["condition_level"] == pytest.approx(0.65)
            assert [r["failsafe_driven"] for r in runs] == [False, False, True]


def test_study_failsafe_rejects_trigger_settings_that_do_not_go_together(tmp_path):
    from typer.testing import CliRunner

    from workbench.cli.main import app

    campaign = tmp_path / "c.toml"
    campaign.write_text('duration_s = 1\n[[runs]]\nname = "a"\n')
    base = [
        "study", "failsafe", "--campaign", str(campaign), "--calibration", str(tmp_path),
        "--monitor", "deep_ensemble", "--out", str(tmp_path / "s"), "--failsafe", "handover",
    ]  # fmt: skip
    runner = CliRunner()
    lonely = runner.invoke(app, [*base, "--trigger", "random"])
    assert lonely.exit_code == 2 and "--trigger random needs --handover-share" in lonely.output
    wrong = runner.invoke(app, [*base, "--condition-level", "0.5"])
    assert (
        wrong.exit_code == 2 and "--condition-level goes with --trigger condition" in wrong.output
    )


def test_the_worst_run_has_the_most_failures_left_then_the_longest_handover(tmp_path):
    from workbench.pipeline.study_failsafe import FailSafeStudy

    def row(name, failures_with, seconds, driven=True):
        return {
            "simulation": name,
            "failures_with": failures_with,
            "intervention_s": seconds,
            "failsafe_driven": driven,
        }

    def worst(rows, **kw):
        study = FailSafeStudy(rows, {}, tmp_path, 0.0, pl.DataFrame(), **kw)
        found = study.worst_run()
        return None if found is None else (found[0]["simulation"], found[1], found[2])

    rows = [row("a", 0, 90.0), row("b", 1, 5.0), row("c", 1, 7.0), row("d", 3, 1.0, False)]
    name, base, acted = worst(rows)
    # d keeps 3 failures but was never driven with the fail-safe (it is its baseline)
    assert name == "c"
    assert (base, acted) == (tmp_path / "baseline" / "c.mcap", tmp_path / "failsafe" / "c.mcap")
    assert worst([row("a", 0, 9.0), row("b", 0, 12.0)])[0] == "b"
    assert worst(rows, baseline_dir=tmp_path / "shared")[1] == tmp_path / "shared" / "c.mcap"
    assert worst([row("d", 3, 1.0, False)]) is None
