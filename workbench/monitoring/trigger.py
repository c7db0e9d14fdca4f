"""What engages the fail-safe (``docs/failsafe.md``): the monitor's alarm, or a reference trigger
that a monitor has to beat to be worth its cost.

Triggers (:data:`TRIGGERS`), each giving the fail-safe's state machine its two booleans per
frame (``alarm``: engage now; ``quiet``: the release rule may count this frame as quiet):

- ``monitor``: the monitor's alarm (the trailing window maximum reaches the engage threshold);
  quiet while that maximum is below the release threshold;
- ``condition``: the condition intensity the simulator logs on ``/sim/condition`` (the
  observation's ``intensity``) reaches a level: a trigger that knows the weather, not the
  network;
- ``random``: one-frame pulses at seeded random times, spaced so that the fail-safe is engaged
  a given share of the time (:class:`RandomTrigger`): a trigger that knows nothing.

The release rule and the minimum hold are the fail-safe's, the same for every trigger.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from workbench.errors import SettingError
from workbench.evaluation.calibration import raises_alarm
from workbench.monitoring.failsafe import TRIGGERS, FailSafe, FailSafeConfig

__all__ = ["TRIGGERS", "ConditionTrigger", "MonitorTrigger", "RandomTrigger", "make_trigger"]
RANDOM_SALT = 0x7A1C  # mixed with the run's seed: the random trigger's times are its own
GAP_SPREAD = 0.5  # gaps are uniform in mean * (1 -/+ GAP_SPREAD)


class MonitorTrigger:
    """The monitor's alarm engages; quiet while the window maximum is below ``release``."""

    def __init__(self, release: float) -> None:
        self.release = release

    def reset(self, spec: Any) -> None:
        """Nothing to reset: the alarm is the monitor's."""

    def signals(self, obs: Any, state: Any, engaged: bool) -> tuple[bool, bool]:
        """(alarm, quiet) for this frame."""
        return state.alarm, not raises_alarm(state.window_max, self.release)


class ConditionTrigger:
    """Engages while the logged condition intensity is at or above ``level``."""

    def __init__(self, level: float) -> None:
        self.level = level

    def reset(self, spec: Any) -> None:
        """Nothing to reset: the intensity is the simulator's."""

    def signals(self, obs: Any, state: Any, engaged: bool) -> tuple[bool, bool]:
        """(alarm, quiet) for this frame."""
        on = float(obs.intensity) >= self.level
        return on, not on


def pulse_hold_s(config: FailSafeConfig, frame_s: float) -> float:
    """How long the fail-safe stays engaged after a one-frame alarm: the state machine replayed
    on a pulse at frame 0 and quiet frames after it (the minimum hold or the quiet period,
    whichever ends later, on the frame grid)."""
    failsafe = FailSafe(replace(config, max_stop_s=None))
    frame_ns = int(round(frame_s * 1e9))
    failsafe.update(0, True, False)
    frame = 1
    while failsafe.engaged:
        failsafe.update(frame * frame_ns, False, True)
        frame += 1
    return failsafe.engaged_frames * frame_s


class RandomTrigger:
    """One-frame alarms at seeded random times, so that the fail-safe is engaged a share
    ``share`` of the run's time.

    Each pulse engages the fail-safe for :func:`pulse_hold_s` seconds ``H`` (the release rule
    sees quiet frames after it); the next pulse comes a gap after the release, drawn uniformly
    from ``mean * (1 - GAP_SPREAD)`` to ``mean * (1 + GAP_SPREAD)`` with
    ``mean = H (1 - share) / share``, so the engaged share of a long run is
    ``H / (H + mean) = share``. A uniform rather than an exponential gap: the times are still
    random, but a run of a few engagements lands near the share asked for. The run starts at a
    uniformly random phase of a cycle (engaged at its first frame with probability ``share``,
    else after the rest of a gap), so that short runs are not biased towards autonomy by a
    whole gap at their start. The generator is seeded from the run's seed
    (:data:`RANDOM_SALT`): the same run gets the same times.
    """

    def __init__(self, share: float, config: FailSafeConfig) -> None:
        if not 0.0 < share < 1.0:
            raise SettingError(
                "handover_share", f"{{handover_share}} must be in (0, 1), got {share}"
            )
        self.share = share
        self.config = config
        self._rng = np.random.default_rng(0)
        self._frame_ns = 0
        self._mean_gap_ns = 0.0
        self._hold_ns = 0.0
        self._next_ns: int | None = None

    def reset(self, spec: Any) -> None:
        """Seed the times from the run's seed and size the gaps for its frame rate."""
        frame_s = 1.0 / float(spec.fps)
        hold_s = pulse_hold_s(self.config, frame_s)
        self._rng = np.random.default_rng([RANDOM_SALT, int(spec.seed)])
        self._frame_ns = int(round(frame_s * 1e9))
        self._mean_gap_ns = hold_s * (1.0 - self.share) / self.share * 1e9
        self._hold_ns = hold_s * 1e9
        # a random phase of the first cycle: inside its hold (probability share) engages now
        phase = self._rng.uniform(0.0, self._hold_ns + self._mean_gap_ns)
        self._next_ns = int(round(max(0.0, phase - self._hold_ns)))

    def _gap_ns(self) -> int:
        spread = self._rng.uniform(1.0 - GAP_SPREAD, 1.0 + GAP_SPREAD)
        return int(round(self._mean_gap_ns * spread))

    def signals(self, obs: Any, state: Any, engaged: bool) -> tuple[bool, bool]:
        """(alarm, quiet) for this frame."""
        if engaged:
            self._next_ns = None
            return False, True
        if self._next_ns is None:
            # the fail-safe let go on the previous frame (or the run starts): the gap runs
            # from there
            self._next_ns = int(obs.t_ns) - self._frame_ns + self._gap_ns()
        return int(obs.t_ns) >= self._next_ns, True


def make_trigger(config: FailSafeConfig, release: float) -> Any:
    """The trigger of ``config`` (its ``trigger``, ``condition_level``, ``handover_share``);
    ``release``: the monitor's release threshold."""
    if config.trigger == "monitor":
        return MonitorTrigger(release)
    if config.trigger == "condition":
        if config.condition_level is None:
            raise SettingError(
                "condition_level",
                "the condition trigger needs a condition level ({condition_level}; the study "
                "sets its default from the baseline runs)",
            )
        return ConditionTrigger(config.condition_level)
    if config.handover_share is None:
        raise SettingError("handover_share", "the random trigger needs {handover_share}")
    return RandomTrigger(config.handover_share, config)
