"""What engages the fail-safe: the monitor's alarm, the condition intensity, random times."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from workbench.errors import ConfigError
from workbench.monitoring.alarm import AlarmState
from workbench.monitoring.failsafe import FailSafe, FailSafeConfig
from workbench.monitoring.trigger import (
    ConditionTrigger,
    MonitorTrigger,
    RandomTrigger,
    make_trigger,
    pulse_hold_s,
)

S = 1_000_000_000
FRAME_NS = S // 20


def _obs(frame: int, intensity: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(t_ns=frame * FRAME_NS, intensity=intensity)


def test_a_pulse_holds_the_minimum_hold_or_the_quiet_period_whichever_ends_later():
    # quiet from the frame after the pulse: 2 s of quiet end at 2.05 s, before the 3 s hold
    assert pulse_hold_s(FailSafeConfig("handover"), 0.05) == pytest.approx(3.0)
    # a 4 s quiet period ends at 4.05 s: released on that frame, engaged 81 frames
    assert pulse_hold_s(FailSafeConfig("handover", quiet_s=4.0), 0.05) == pytest.approx(4.05)


def test_monitor_trigger_is_the_alarm_and_quiet_below_the_release_threshold():
    trigger = MonitorTrigger(release=0.5)
    assert trigger.signals(_obs(0), AlarmState(0.9, True, True), False) == (True, False)
    assert trigger.signals(_obs(1), AlarmState(0.6, False, False), True) == (False, False)
    assert trigger.signals(_obs(2), AlarmState(0.4, False, False), True) == (False, True)


def test_condition_trigger_engages_at_the_level_and_is_quiet_below_it():
    trigger = ConditionTrigger(0.5)
    state = AlarmState(0.0, False, False)
    assert trigger.signals(_obs(0, 0.49), state, False) == (False, True)
    assert trigger.signals(_obs(1, 0.5), state, False) == (True, False)  # >=, as alarms are


def _replay(trigger: RandomTrigger, config: FailSafeConfig, frames: int) -> list[bool]:
    failsafe, engaged = FailSafe(config), []
    state = AlarmState(0.0, False, False)
    for frame in range(frames):
        alarm, quiet = trigger.signals(_obs(frame), state, failsafe.engaged)
        engaged.append(failsafe.update(frame * FRAME_NS, alarm, quiet).engaged)
    return engaged


@pytest.mark.parametrize("share", [0.1, 0.3, 0.6])
def test_random_trigger_engages_the_share_asked_for_over_a_long_run(share):
    config = FailSafeConfig("handover", trigger="random", handover_share=share)
    trigger = RandomTrigger(share, config)
    trigger.reset(SimpleNamespace(fps=20, seed=4))
    engaged = _replay(trigger, config, 20 * 3600)  # an hour at 20 Hz: ~hundreds of pulses
    assert sum(engaged) / len(engaged) == pytest.approx(share, abs=0.01)
    # every engagement lasts the pulse's hold (60 frames): the release rule is the same
    starts = [i for i in range(1, len(engaged)) if engaged[i] and not engaged[i - 1]]
    ends = [i for i in range(1, len(engaged)) if engaged[i - 1] and not engaged[i]]
    assert {end - start for start, end in zip(starts, ends, strict=False)} == {60}


def test_random_trigger_is_unbiased_on_short_runs():
    # a run starts at a random phase of a cycle: 30 s runs engage the share on average too
    config = FailSafeConfig("handover", trigger="random", handover_share=0.3)
    shares = []
    for seed in range(100):
        trigger = RandomTrigger(0.3, config)
        trigger.reset(SimpleNamespace(fps=20, seed=seed))
        engaged = _replay(trigger, config, 20 * 30)
        shares.append(sum(engaged) / len(engaged))
    assert sum(shares) / len(shares) == pytest.approx(0.3, abs=0.02)
    assert len(set(shares)) > 10  # runs differ: the times are random


def test_random_trigger_times_are_seeded_by_the_run():
    config = FailSafeConfig("handover", trigger="random", handover_share=0.3)

    def times(seed: int) -> list[bool]:
        trigger = RandomTrigger(0.3, config)
        trigger.reset(SimpleNamespace(fps=20, seed=seed))
        return _replay(trigger, config, 2000)

    assert times(1) == times(1) and times(1) != times(2)


def test_trigger_settings_are_checked():
    with pytest.raises(ConfigError, match="^trigger must be one of monitor, condition, random"):
        FailSafeConfig("handover", trigger="weather")
    with pytest.raises(ConfigError, match="^trigger random needs handover_share"):
        FailSafeConfig("handover", trigger="random")
    with pytest.raises(ConfigError, match=r"^handover_share .* must be in \(0, 1\), got 1.0"):
        FailSafeConfig("handover", trigger="random", handover_share=1.0)
    with pytest.raises(ConfigError, match="^condition_level goes with trigger condition"):
        FailSafeConfig("handover", condition_level=0.5)
    with pytest.raises(ConfigError, match=r"must be in \(0, 1\], got 0.0"):
        FailSafeConfig("handover", trigger="condition", condition_level=0.0)
    with pytest.raises(ConfigError, match="needs a condition level"):
        make_trigger(FailSafeConfig("handover", trigger="condition"), 0.5)


def test_the_default_fallback_sees_only_the_camera():
    assert FailSafeConfig("handover").fallback == "lanekeeper"
