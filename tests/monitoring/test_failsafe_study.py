"""The fail-safe study over a two-run campaign: failures prevented, interventions, latency."""

from __future__ import annotations

import polars as pl
import pytest

from tests.monitoring.test_online_monitor import BrightnessScorer, LateExpert
from workbench.errors import UsageError
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.online import MonitorConfig, OnlineMonitor
from workbench.pipeline.campaign import parse_campaign
from workbench.pipeline.failsafe_study import failsafe_study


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
    from workbench.pipeline.failsafe_study import arm_dir, study_log_path, study_table_path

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
    with pytest.raises(UsageError, match="--threads must be at least 1"):
        failsafe_study(runs, monitor, FailSafeConfig("slow"), tmp_path / "x", threads=0)
