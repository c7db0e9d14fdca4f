"""The alarm rule on synthetic score streams, and the fail-safe state machine with its release
rule (hysteresis, quiet period, minimum hold, maximum stop)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError
from workbench.monitoring import FailSafe, FailSafeConfig, WindowMaxAlarm, alarm_series
from workbench.monitoring.failsafe import engaged_series

FPS = 4  # 250 ms frames keep the cases hand-checkable
T = (np.arange(12) * 1e9 / FPS).astype(np.int64)


def test_alarm_lasts_one_window_after_the_last_exceeding_frame():
    scores = np.array([0, 0, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0], float)
    monitor = WindowMaxAlarm(threshold=1.0, window_s=1.0)
    states = [monitor.update(int(t), s) for t, s in zip(T, scores, strict=True)]
    # frame 2 (t=0.5 s) exceeds; the window (t-1, t] still holds it up to t=1.25 s (frame 5)
    assert [s.alarm for s in states] == [False, False, True, True, True, True] + [False] * 6
    assert [s.raised for s in states].count(True) == 1 and states[2].raised
    assert states[4].window_max == 5.0 and states[6].window_max == 0.0


def test_equal_to_threshold_is_an_alarm():
    # the alarm rule of evaluation and viewer (workbench.evaluation.calibration.raises_alarm)
    monitor = WindowMaxAlarm(threshold=2.0)
    assert not monitor.update(0, 1.9999999).alarm
    assert monitor.update(1, 2.0).alarm


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0, 10), min_size=1, max_size=60),
    st.floats(0, 10),
    st.sampled_from([0.25, 0.5, 1.0, 2.0]),
)
def test_streaming_equals_vectorised(scores, threshold, window_s):
    t = (np.arange(len(scores)) * 1e9 / FPS).astype(np.int64)
    monitor = WindowMaxAlarm(threshold, window_s)
    streamed = [monitor.update(int(ti), s).alarm for ti, s in zip(t, scores, strict=True)]
    assert streamed == alarm_series(t, np.array(scores), threshold, window_s).tolist()


# The release rule on hand-made streams. A one-frame window (0.25 s at 4 fps) makes the window
# maximum the frame's own score, so every case can be followed frame by frame.
ONE_FRAME = 1.0 / FPS


def _engaged(scores, release=None, **config):
    t = (np.arange(len(scores)) * 1e9 / FPS).astype(np.int64)
    settings = {"mode": "slow", "quiet_s": 1.0, "min_hold_s": 0.0, **config}
    return engaged_series(
        t, np.asarray(scores, float), FailSafeConfig(**settings), 1.0, release, ONE_FRAME
    ).tolist()


def test_release_waits_for_the_quiet_period_below_the_lower_threshold():
    scores = [0, 2, 0.7, 0.7] + [0.3] * 8
    # engaged at frame 1 (t 0.25 s); 0.7 is under the engage threshold 1 but not under the
    # release threshold 0.5: quiet only from frame 4 (1.0 s), released 1 s later (frame 8)
    assert _engaged(scores, release=0.5) == [False] + [True] * 7 + [False] * 4
    # without hysteresis the 0.7s count as quiet: quiet from frame 2, released at frame 6
    assert _engaged(scores) == [False] + [True] * 5 + [False] * 6


def test_a_score_above_the_release_threshold_restarts_the_quiet_period():
    scores = [2, 0.3, 0.3, 0.6, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]
    # quiet from 0.25 s, broken at frame 3 (0.6 >= 0.5); quiet again from frame 4 (1.0 s):
    # released at frame 8 (2.0 s)
    assert _engaged(scores, release=0.5) == [True] * 8 + [False] * 2


def test_min_hold_keeps_a_short_alarm_engaged():
    scores = [0, 2] + [0.0] * 14
    # quiet from frame 2 would release at frame 6, but min_hold 3 s from 0.25 s: frame 13
    assert _engaged(scores, min_hold_s=3.0) == [False] + [True] * 12 + [False] * 3


def test_stop_mode_strands_after_max_stop():
    failsafe = FailSafe(FailSafeConfig(mode="stop", max_stop_s=1.0, min_hold_s=0.0))
    actions = [failsafe.update(int(t), True) for t in T[:6]]
    # engaged at 0 s; 1 s engaged at frame 4
    assert [a.stranded for a in actions] == [False] * 4 + [True] * 2
    assert all(a.target_speed == 0.0 for a in actions) and failsafe.stranded
    assert failsafe.interventions == 1


def test_failsafe_counts_interventions_and_targets_the_safe_speed():
    failsafe = FailSafe(FailSafeConfig(mode="slow", safe_speed=3.0, quiet_s=0.5, min_hold_s=0))
    alarms = [False, True, False, False, False, True, False]
    actions = [failsafe.update(int(t), a) for t, a in zip(T[: len(alarms)], alarms, strict=True)]
    # quiet from frame 2 (0.5 s), released at frame 4 (1.0 s); engaged again at frame 5
    assert [a.engaged for a in actions] == [False, True, True, True, False, True, True]
    assert [a.target_speed for a in actions][:3] == [None, 3.0, 3.0]
    assert failsafe.interventions == 2


def test_modes_and_configs_are_validated():
    assert FailSafeConfig(mode="stop").target_speed == 0.0
    assert FailSafeConfig(mode="handover", safe_speed=4.0).target_speed == 4.0
    with pytest.raises(ConfigError, match="slow, stop, handover"):
        FailSafeConfig(mode="swerve")
    with pytest.raises(ConfigError, match="expert, lanekeeper"):
        FailSafeConfig(mode="handover", fallback="autopilot")
    with pytest.raises(ConfigError, match="max_stop_s"):
        FailSafeConfig(mode="stop", max_stop_s=0)
    with pytest.raises(ConfigError):
        WindowMaxAlarm(float("nan"))
