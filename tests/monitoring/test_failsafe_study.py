"""The fail-safe study over a two-run campaign: failures prevented, interventions, latency."""

from __future__ import annotations

import polars as pl
import pytest

from tests.monitoring.test_online_monitor import BrightnessScorer, LateExpert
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

    def monitor():
        return OnlineMonitor(
            BrightnessScorer(),
            "sky",
            MonitorConfig(threshold=0.1, failsafe=FailSafeConfig("slow", safe_speed=3.0)),
        )

    study = failsafe_study(
        runs, monitor, tmp_path / "study", driver_for=lambda run: LateExpert("lake"), quiet=True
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
    totals = study.totals()
    assert totals.filter(pl.col("role") == "nominal")["interventions"].item() == 1


def test_study_folder_layout(tmp_path):
    from workbench.pipeline.failsafe_study import arm_dir, study_log_path, study_table_path

    assert study_log_path(tmp_path, "baseline", "r1") == tmp_path / "baseline" / "r1.mcap"
    assert study_log_path(tmp_path, "failsafe", "r1") == arm_dir(tmp_path, "failsafe") / "r1.mcap"
    assert study_table_path(tmp_path) == tmp_path / "failsafe.parquet"
    with pytest.raises(ValueError, match="arm must be one of baseline, failsafe"):
        arm_dir(tmp_path, "handover")
