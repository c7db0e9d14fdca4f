"""The online monitor in the closed loop: logged channels, and a fail-safe that prevents
failures."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from workbench.io import LogWriter, SimulationInfo, read_frame_table
from workbench.io.episode_log import McapRecorder
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.online import ALARM_TOPIC, FAILSAFE_TOPIC, MonitorConfig, OnlineMonitor
from workbench.scoring.base import FrameScores
from workbench.sim.drivers import ExpertDriver
from workbench.sim.episode import EpisodeSpec, run_episode
from workbench.sim.track import make_track


class BrightnessScorer:
    """A tiny real scorer: the mean brightness of the frame's top rows (the sky), in [0, 1]."""

    name = "brightness"
    config = None
    outputs = ("",)

    def reset(self) -> None:
        pass

    def score(self, frames: np.ndarray) -> dict[str, FrameScores]:
        return {"": FrameScores(score=frames[:, :20].mean(axis=(1, 2, 3)) / 255.0)}


class LateExpert:
    """The expert, acting on what it saw half a second ago: fine slowly, off the road at speed."""

    name = "late-expert"
    sha256 = ""

    def __init__(self, track_name: str, delay_frames: int = 10) -> None:
        self.expert = ExpertDriver(make_track(track_name), noise=0.0)
        self.delay = delay_frames

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)
        self.queue: deque[float] = deque()

    def act(self, obs) -> float:
        self.queue.append(self.expert.act(obs))
        return self.queue.popleft() if len(self.queue) > self.delay else 0.0


SPEC = EpisodeSpec(track="lake", duration_s=16, speed=8.0, seed=3)


def _run(monitor, log=None):
    recorder = McapRecorder(log, SPEC.jpeg_quality) if log is not None else None
    return run_episode(
        SPEC, LateExpert("lake"), monitors=[monitor] if monitor else [], recorder=recorder
    )


@pytest.mark.slow
def test_failsafe_prevents_the_failures_of_the_same_run_without_it(tmp_path):
    baseline = _run(None)
    assert baseline.failures >= 1  # the late driver leaves the road at cruising speed
    # the sky is bright in nominal weather: a threshold below it keeps the alarm on
    monitor = OnlineMonitor(
        BrightnessScorer(),
        "sky",
        MonitorConfig(threshold=0.1, failsafe=FailSafeConfig("slow", safe_speed=3.0)),
    )
    protected = _run(monitor)
    assert protected.failures == 0
    assert monitor.report.interventions == 1 and monitor.report.alarms == 1
    # a monitor whose threshold is never crossed changes nothing
    quiet = OnlineMonitor(
        BrightnessScorer(), "sky", MonitorConfig(threshold=1.0, failsafe=FailSafeConfig("slow"))
    )
    assert _run(quiet).failures == baseline.failures and quiet.report.interventions == 0


@pytest.mark.slow
def test_monitored_log_carries_score_threshold_and_alarm_channels(tmp_path):
    path = tmp_path / "monitored.mcap"
    monitor = OnlineMonitor(
        BrightnessScorer(),
        "sky",
        MonitorConfig(threshold=0.1, confidence=0.999, failsafe=FailSafeConfig("stop")),
    )
    info = SimulationInfo(name="m", benchmark="b", role="anomalous", origin="workbench-sim")
    with LogWriter(path, info) as log:
        _run(monitor, log)
    table = read_frame_table(path)
    df = table.df
    assert df.height == SPEC.n_frames()
    assert df["score:sky"].is_between(0, 1).all()
    assert (df["score:sky:threshold"] == 0.1).all()
    assert df["score:sky:alarm"].all()
    from workbench.io import LogReader

    with LogReader(path) as reader:
        topics = reader.topics()
        record = reader.metadata()["monitor"]
    assert (
        topics[ALARM_TOPIC].message_count == df.height
        and topics[FAILSAFE_TOPIC].message_count == df.height
    )
    assert '"mode": "stop"' in record["failsafe"] and float(record["latency_ms_p50"]) > 0
    # stopped: the car brakes to a halt and stays there
    assert df["speed"][-1] == pytest.approx(0.0, abs=1e-6)


def _handover(fallback: str) -> OnlineMonitor:
    # the sky is bright in nominal weather: a threshold below it keeps the alarm on, so the
    # fallback drives from the first frame
    return OnlineMonitor(
        BrightnessScorer(),
        "sky",
        MonitorConfig(threshold=0.1, failsafe=FailSafeConfig("handover", fallback=fallback)),
    )


@pytest.mark.slow
@pytest.mark.parametrize("fallback", ["expert", "lanekeeper"])
def test_handover_avoids_the_failure_the_same_seed_has_without_it(fallback):
    baseline = _run(None)
    assert baseline.failures >= 1  # the late driver leaves the road at cruising speed
    monitor = _handover(fallback)
    protected = _run(monitor)
    assert protected.failures == 0
    report = monitor.report
    assert report.interventions == 1 and report.autonomous_m == 0.0  # the fallback drove
    assert report.distance_m > 0 and report.time_to_safe_s  # it braked to the safe speed
    assert report.time_to_safe_s[0] < 3.0
