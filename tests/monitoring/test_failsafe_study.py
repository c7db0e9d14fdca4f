"""The fail-safe study over a two-run campaign: failures prevented, interventions, latency."""

from __future__ import annotations

import polars as pl
import pytest

from tests.monitoring.test_online_monitor import BrightnessScorer, LateExpert
from workbench.errors import SettingError
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.online import MonitorConfig, OnlineMonitor
from workbench.pipeline.study_failsafe import failsafe_study
from workbench.sim.campaign import parse_campaign


@pytest.mark.slow
def test_study_counts_prevented_failures_and_nominal_interventions(tmp_path):
    runs = parse_campaign(
        {
            "duration_s": 16,
            "runs": [
                {"name": "late-nominal", "role": "nominal", "track": "lake", "seed": 3},
                {
                    "name": "late-fog",
                    "role": "anomalous",
                    "track": "lake",
                    "condition": "fog:0.3",
                    "seed": 3,
                },
            ],
        },
        tmp_path,
    )

    def monitor(failsafe):
        return OnlineMonitor(BrightnessScorer(), "sky", MonitorConfig(0.1, failsafe=failsafe))

    study = failsafe_study(
        runs,
        monitor,
        FailSafeConfig("slow", safe_speed=3.0),
        tmp_path / "study",
        driver_for=lambda run: LateExpert("lake"),
        quiet=True,
    )
    table = study.table
    assert table["simulation"].to_list() == ["late-nominal", "late-fog"]
    assert (table["failures_without"] >= 1).all() and (table["failures_with"] == 0).all()
    assert table["prevented"].to_list() == table["failures_without"].to_list()
    assert (table["interventions"] == 1).all() and (table["intervention_s"] > 15).all()
    assert (table["laps_with"] < table["laps_without"]).all()  # slower: less distance in 16 s
    assert (table["latency_ms_p99"] >= table["latency_ms_p50"]).all()
    assert pl.read_parquet(tmp_path / "study" / "failsafe.parquet").height == 2
    assert (tmp_path / "study" / "failsafe" / "late-fog.mcap").exists()
    assert (tmp_path / "study" / "baseline" / "late-fog.json").exists()
    totals = study.totals()
    assert totals.filter(pl.col("role") == "nominal")["interventions"].item() == 1
    # the alarm is on from the first frame: every failure was warned the full 10 s ahead, or
    # as long as the run had lasted
    summary = study.summary
    leads = [lead for leads in table["lead_time_s"].to_list() for lead in leads]
    assert all(lead is not None and 0 < lead <= 10 for lead in leads)
    assert summary["lead_time_s"]["n"] == len(leads) and summary["lead_time_s"]["unwarned"] == 0
    assert summary["prevented_fraction"] == 1.0 and summary["caused"] == 0
    assert summary["autonomy_ratio_nominal"] == 0.0 and summary["stranded"] == 0
    # the nominal run was not calibrated on (no calibration record): every window alarmed
    assert summary["nominal_false_alarm_rate"] == 1.0 and summary["held_out_nominal_runs"] == 1


def test_study_folder_layout(tmp_path):
    from workbench.pipeline.study_failsafe import arm_dir, study_log_path, study_table_path

    assert study_log_path(tmp_path, "baseline", "r1") == tmp_path / "baseline" / "r1.mcap"
    assert study_log_path(tmp_path, "failsafe", "r1") == arm_dir(tmp_path, "failsafe") / "r1.mcap"
    assert study_table_path(tmp_path) == tmp_path / "failsafe.parquet"
    with pytest.raises(ValueError, match="arm must be one of baseline, failsafe"):
        arm_dir(tmp_path, "handover")


class ThreadCountingExpert(LateExpert):
    """The late expert, noting how many torch threads it is driven with."""

    def __init__(self, track_name: str, seen: set[int]) -> None:
        super().__init__(track_name)
        self.seen = seen

    def act(self, obs) -> float:
        import torch

        self.seen.add(torch.get_num_threads())
        return super().act(obs)


def test_study_runs_on_the_threads_asked_for(tmp_path):
    import torch

    runs = parse_campaign(
        {"duration_s": 0.5, "runs": [{"name": "short", "track": "lake"}]}, tmp_path
    )
    seen: set[int] = set()

    def monitor(failsafe):
        return OnlineMonitor(BrightnessScorer(), "sky", MonitorConfig(0.1, failsafe=failsafe))

    before = torch.get_num_threads()
    failsafe_study(
        runs,
        monitor,
        FailSafeConfig("slow"),
        tmp_path / "study",
        driver_for=lambda run: ThreadCountingExpert("lake", seen),
        threads=2,
        quiet=True,
    )
    assert seen == {2} and torch.get_num_threads() == before  # restored after each run
    with pytest.raises(SettingError, match="threads must be at least 1"):
        failsafe_study(runs, monitor, FailSafeConfig("slow"), tmp_path / "x", threads=0)


def _sky_monitor(failsafe):
    return OnlineMonitor(BrightnessScorer(), "sky", MonitorConfig(0.1, failsafe=failsafe))


@pytest.mark.slow
def test_random_trigger_hands_over_the_share_asked_for_and_the_groups_add_up(tmp_path):
    runs = parse_campaign(
        {
            "duration_s": 60,
            "fps": 5,
            "runs": [
                {"name": "fog-{seed}", "condition": "fog:0.3", "seed": [1, 2, 3]},
                {"name": "calm", "role": "nominal", "seed": 1},
            ],
        },
        tmp_path,
    )
    study = failsafe_study(
        runs,
        _sky_monitor,
        # a 1 s hold: about 70 engagements in the three runs' 180 s
        FailSafeConfig(
            "handover", min_hold_s=1.0, quiet_s=0.5, trigger="random", handover_share=0.3
        ),
        tmp_path / "study",
        driver_for=lambda run: LateExpert("lake"),
        quiet=True,
    )
    anomalous = [row for row in study.runs if row["role"] == "anomalous"]
    engaged = sum(row["intervention_s"] for row in anomalous)
    driven = sum(row["duration_s"] for row in anomalous)
    assert engaged / driven == pytest.approx(0.3, abs=0.05)
    assert all(row["failsafe_driven"] and row["trigger"] == "random" for row in study.runs)
    summary = study.summary
    assert summary["trigger"] == "random" and summary["handover_share_target"] == 0.3
    for key, group in (("anomalous_failing", True), ("anomalous_failure_free", False)):
        rows = [row for row in anomalous if (row["failures_without"] > 0) == group]
        seconds = sum(row["duration_s"] for row in rows)
        expected = sum(row["intervention_s"] for row in rows) / seconds if rows else None
        assert summary[key]["runs"] == len(rows)
        assert summary[key]["handover_share"] == pytest.approx(expected)
    assert all(row["duration_s"] == pytest.approx(60.0, abs=0.2) for row in study.runs)


@pytest.mark.slow
def test_condition_trigger_defaults_to_the_median_intensity_at_the_first_alarm(tmp_path):
    runs = parse_campaign(
        {
            "duration_s": 3,
            "runs": [
                {"name": "calm", "role": "nominal"},
                {"name": "fog-{condition}", "condition": ["fog:0.3", "fog:0.6"]},
                {"name": "mutant", "role": "anomalous"},  # no condition: no intensity to read
            ],
        },
        tmp_path,
    )
    study = failsafe_study(
        runs,
        _sky_monitor,  # the bright sky alarms at the first frame of every run
        FailSafeConfig("handover", trigger="condition"),
        tmp_path / "study",
        driver_for=lambda run: LateExpert("lake"),
        quiet=True,
    )
    assert study.summary["condition_level"] == pytest.approx(0.45)  # median of 0.3 and 0.6
    rows = {row["simulation"]: row for row in study.runs}
    assert rows["fog-fog-0.3"]["first_alarm_intensity"] == pytest.approx(0.3)
    # below the level the fail-safe never engages, so those runs are not driven again
    assert [name for name, row in rows.items() if row["failsafe_driven"]] == ["fog-fog-0.6"]
    assert rows["fog-fog-0.6"]["interventions"] == 1
    # a run taken from its baseline counts its alarms against the study's threshold
    assert rows["fog-fog-0.3"]["alarms"] == rows["calm"]["alarms"] == 1
    assert rows["fog-fog-0.6"]["intervention_s"] == pytest.approx(3.0, abs=0.06)
