"""N1: a fail-safe study record is keyed by the sha256 of every model behind it, so a driver or
a monitor model replaced at the same path is driven again instead of reused."""

from __future__ import annotations

from tests.monitoring.test_online_monitor import BrightnessScorer
from workbench.monitoring.online import MonitorConfig, OnlineMonitor
from workbench.pipeline.study_failsafe import _key
from workbench.sim.campaign import parse_campaign


def _monitor(scorer_text: str | None = None) -> OnlineMonitor:
    calibration = {} if scorer_text is None else {"scorer": scorer_text}
    config = MonitorConfig(0.1, calibration=calibration)
    return OnlineMonitor(BrightnessScorer(), "sky", config)


def test_replacing_the_driver_at_the_same_path_changes_the_record_key(tmp_path):
    driver = tmp_path / "driver.safetensors"
    driver.write_bytes(b"old weights")
    (run,) = parse_campaign(
        {"duration_s": 1, "runs": [{"name": "r", "track": "lake", "driver": str(driver)}]},
        tmp_path,
    )
    before = _key(run, _monitor())
    driver.write_bytes(b"new weights")
    assert _key(run, _monitor()) != before


def test_replacing_the_monitor_model_at_the_same_path_changes_the_record_key(tmp_path):
    model = tmp_path / "monitor.safetensors"
    model.write_bytes(b"old weights")
    (run,) = parse_campaign({"duration_s": 1, "runs": [{"name": "r", "track": "lake"}]}, tmp_path)
    text = f"mc_dropout:model={model}"
    before = _key(run, _monitor(text))
    assert _key(run, _monitor(text)) == before  # the same models: the record is reused
    model.write_bytes(b"new weights")
    assert _key(run, _monitor(text)) != before


def test_a_study_drives_again_a_run_whose_log_has_a_damaged_chunk(tmp_path):
    """N3: the study's resume checks the log's chunks, not only that the record matches."""
    from tests.sim.test_simulate_round3 import _damage_a_chunk_crc
    from workbench.monitoring.failsafe import FailSafeConfig
    from workbench.pipeline.study_failsafe import failsafe_study

    runs = parse_campaign({"duration_s": 0.3, "runs": [{"name": "r", "track": "oval"}]}, tmp_path)

    def monitor(failsafe):
        return OnlineMonitor(BrightnessScorer(), "sky", MonitorConfig(1e9, failsafe=failsafe))

    def study():
        return failsafe_study(runs, monitor, FailSafeConfig("slow"), tmp_path / "s", quiet=True)

    from workbench.io import LogReader

    study()
    log = tmp_path / "s" / "baseline" / "r.mcap"
    _damage_a_chunk_crc(log)
    study()
    with LogReader(log) as reader:
        reader.check_chunks()  # recorded again (the monitor's latencies make other bytes)
