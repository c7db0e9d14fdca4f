"""The fail-safe: what the car does while the monitor does not trust the network, and when it
trusts it again (``docs/failsafe.md``).

Modes (:data:`MODES`):

- ``slow``: the cruise target drops to ``safe_speed``; the network keeps steering;
- ``stop``: a minimal-risk manoeuvre: brake to a halt while the network keeps the lane, hold,
  resume under the release rule; after ``max_stop_s`` engaged the run ends *stranded*;
- ``handover``: a fallback controller (:mod:`workbench.monitoring.fallback`) steers at
  ``safe_speed``.

The release rule has hysteresis: the fail-safe engages when the trailing-window maximum raises
an alarm against the engage threshold; it releases only when that maximum has stayed below the
lower release threshold for ``quiet_s`` seconds *and* at least ``min_hold_s`` seconds have
passed since it engaged. The state machine sees two booleans per frame (``alarm``, ``quiet``);
the thresholds are the monitor's (:mod:`workbench.monitoring.online`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.errors import ConfigError, SettingError

MODES = ("slow", "stop", "handover")
TRIGGERS = ("monitor", "condition", "random")  # what engages it (workbench.monitoring.trigger)
STOPPED_SPEED = 0.1  # m/s: a car slower than this counts as halted (the "safe" state of stop)


@dataclass(frozen=True)
class FailSafeConfig:
    """How the fail-safe acts (speeds in m/s, times in seconds).

    Attributes:
        mode: ``slow``, ``stop`` or ``handover``.
        safe_speed: cruise target while engaged in ``slow`` and ``handover``.
        quiet_s: how long the window maximum must stay below the release threshold.
        min_hold_s: shortest intervention. Default 3 s: braking from 12 m/s (the fastest run of
            the benchmark campaign) to the 3 m/s safe speed takes about 1.5 s at the cruise
            controller's deceleration, so an intervention is never released before it has
            taken effect, with a margin for the car to settle.
        max_stop_s: in ``stop`` mode, the run ends stranded after this long engaged (None: it
            may wait forever, up to the run's frame cap).
        fallback: in ``handover`` mode, who steers: ``lanekeeper`` (the default: it sees only
            the camera frame) or ``expert`` (privileged: the true lane geometry).
        trigger: what engages it (:data:`TRIGGERS`): the ``monitor``'s alarm, or a reference
            trigger (:mod:`workbench.monitoring.trigger`).
        condition_level: with the ``condition`` trigger, the intensity at which it engages
            (None: not set yet; the study sets its default from the baseline runs).
        handover_share: with the ``random`` trigger, the share of the time it is to be engaged.
    """

    mode: str = "slow"
    safe_speed: float = 3.0
    quiet_s: float = 2.0
    min_hold_s: float = 3.0
    max_stop_s: float | None = 30.0
    fallback: str = "lanekeeper"
    trigger: str = "monitor"
    condition_level: float | None = None
    handover_share: float | None = None

    def __post_init__(self) -> None:
        from workbench.monitoring.fallback import FALLBACKS

        if self.mode not in MODES:
            raise SettingError(
                "mode", f"{{mode}} must be one of {', '.join(MODES)}, got '{self.mode}'"
            )
        if self.fallback not in FALLBACKS:
            raise SettingError(
                "fallback",
                f"{{fallback}} must be one of {', '.join(FALLBACKS)}, got '{self.fallback}'",
            )
        if not (self.safe_speed >= 0 and self.quiet_s >= 0 and self.min_hold_s >= 0):
            raise ConfigError(
                "fail-safe safe_speed, quiet_s and min_hold_s must be >= 0, "
                f"got {self.safe_speed}, {self.quiet_s}, {self.min_hold_s}"
            )
        if self.max_stop_s is not None and not self.max_stop_s > 0:
            raise ConfigError(f"fail-safe max_stop_s must be > 0 s, got {self.max_stop_s}")
        self._check_trigger()

    def _check_trigger(self) -> None:
        if self.trigger not in TRIGGERS:
            raise SettingError(
                "trigger", f"{{trigger}} must be one of {', '.join(TRIGGERS)}, got '{self.trigger}'"
            )
        level, share = self.condition_level, self.handover_share
        if level is not None and not (self.trigger == "condition" and 0.0 < level <= 1.0):
            raise SettingError(
                ("condition_level", "trigger"),
                "{condition_level} goes with {trigger} condition and must be in (0, 1], "
                f"got {level}",
            )
        if share is not None and not (self.trigger == "random" and 0.0 < share < 1.0):
            raise SettingError(
                ("handover_share", "trigger"),
                "{handover_share} goes with {trigger} random and must be in (0, 1), "
                f"got {share}",
            )
        if self.trigger == "random" and share is None:
            raise SettingError(
                ("handover_share", "trigger"), "{trigger} random needs {handover_share} S"
            )

    @property
    def target_speed(self) -> float:
        """The cruise target while engaged."""
        return 0.0 if self.mode == "stop" else self.safe_speed

    @property
    def safe_below(self) -> float:
        """The speed under which the car counts as made safe (time-to-safe ends there)."""
        return STOPPED_SPEED if self.mode == "stop" else self.safe_speed + STOPPED_SPEED


@dataclass(frozen=True)
class FailSafeAction:
    """What the fail-safe asks of the vehicle this frame."""

    engaged: bool
    target_speed: float | None  # None: no override, the cruise controller's own target
    engaged_now: bool  # this frame started an intervention
    stranded: bool = False  # stop mode held longer than max_stop_s: the run ends here


class FailSafe:
    """The two-state machine (cruising / intervening) with the hysteresis release rule."""

    def __init__(self, config: FailSafeConfig) -> None:
        self.config = config
        self.interventions = 0
        self.engaged_frames = 0
        self.stranded = False
        self._engaged = False
        self._engaged_ns = 0
        self._quiet_since_ns: int | None = None

    @property
    def engaged(self) -> bool:
        return self._engaged

    def update(self, t_ns: int, alarm: bool, quiet: bool | None = None) -> FailSafeAction:
        """Feed one frame: ``alarm`` (the window maximum reached the engage threshold) and
        ``quiet`` (it is below the release threshold; None: ``not alarm``, no hysteresis).
        Returns the action for the next control step."""
        quiet = (not alarm) if quiet is None else bool(quiet and not alarm)
        config = self.config
        engaged_now = False
        if not self._engaged:
            if alarm:
                self._engaged, engaged_now = True, True
                self._engaged_ns, self._quiet_since_ns = t_ns, None
                self.interventions += 1
        elif not quiet:
            self._quiet_since_ns = None
        else:
            if self._quiet_since_ns is None:
                self._quiet_since_ns = t_ns
            quiet_long = t_ns - self._quiet_since_ns >= config.quiet_s * 1e9
            held_long = t_ns - self._engaged_ns >= config.min_hold_s * 1e9
            if quiet_long and held_long:
                self._engaged = False
        stranded = (
            self._engaged
            and config.mode == "stop"
            and config.max_stop_s is not None
            and t_ns - self._engaged_ns >= config.max_stop_s * 1e9
        )
        self.stranded = self.stranded or stranded
        self.engaged_frames += int(self._engaged)
        return FailSafeAction(
            engaged=self._engaged,
            target_speed=config.target_speed if self._engaged else None,
            engaged_now=engaged_now,
            stranded=stranded,
        )


def engaged_series(
    t_ns: np.ndarray,
    scores: np.ndarray,
    config: FailSafeConfig,
    threshold: float,
    release: float | None = None,
    window_s: float = 1.0,
) -> np.ndarray:
    """Replay the online decision over a recorded score stream: the trailing-window alarm
    against ``threshold``, the release rule against ``release`` (None: ``threshold``).

    Returns:
        ``(n,)`` bool: the fail-safe is engaged after frame ``i``.
    """
    from workbench.evaluation.calibration import raises_alarm
    from workbench.monitoring.alarm import WindowMaxAlarm

    alarm = WindowMaxAlarm(threshold, window_s)
    failsafe = FailSafe(config)
    release = threshold if release is None else release
    engaged = np.zeros(len(t_ns), dtype=bool)
    for i, (t, score) in enumerate(zip(t_ns, scores, strict=True)):
        state = alarm.update(int(t), float(score))
        quiet = not raises_alarm(state.window_max, release)
        engaged[i] = failsafe.update(int(t), state.alarm, quiet).engaged
    return engaged
