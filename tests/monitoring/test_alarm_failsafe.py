"""The alarm rule on synthetic score streams, and the fail-safe state machine."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError
from workbench.monitoring import FailSafe, FailSafeConfig, WindowMaxAlarm, alarm_series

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


def test_failsafe_engages_on_alarm_and_releases_after_quiet_period():
    failsafe = FailSafe(FailSafeConfig(mode="slow", safe_speed=3.0, quiet_s=1.0))
    alarms = [False, True, True, False, False, False, False, False, True, False]
    actions = [failsafe.update(int(t), a) for t, a in zip(T[: len(alarms)], alarms, strict=True)]
    # engaged from frame 1; the last alarm at frame 2 (0.5 s) -> released at frame 6 (1.5 s)
    assert [a.engaged for a in actions] == [
        False,
        True,
        True,
        True,
        True,
        True,
        False,
        False,
        True,
        True,
    ]
    assert [a.target_speed for a in actions][:3] == [None, 3.0, 3.0]
    assert failsafe.interventions == 2


def test_stop_mode_targets_zero_and_configs_are_validated():
    assert FailSafeConfig(mode="stop").target_speed == 0.0
    with pytest.raises(ConfigError, match="slow, stop"):
        FailSafeConfig(mode="swerve")
    with pytest.raises(ConfigError):
        WindowMaxAlarm(float("nan"))
