"""The fail-safe: act on the monitor's alarm by slowing down or stopping, resume when quiet.

The paper names failure prediction as the trigger of a fail-safe mechanism and leaves the
mechanism to future work; this is a simple, explicit one. While engaged, the cruise speed
target is lowered to ``safe_speed`` (``slow``) or to 0 (``stop``); the fail-safe releases after
``quiet_s`` seconds without an alarm.
"""

from __future__ import annotations

from dataclasses import dataclass

from workbench.errors import ConfigError

MODES = ("slow", "stop")


@dataclass(frozen=True)
class FailSafeConfig:
    """How the fail-safe acts (speeds in m/s, times in seconds)."""

    mode: str = "slow"
    safe_speed: float = 3.0
    quiet_s: float = 2.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"--failsafe must be one of {', '.join(MODES)}, got '{self.mode}'")
        if self.safe_speed < 0 or self.quiet_s < 0:
            raise ConfigError(
                "fail-safe safe_speed and quiet_s must be >= 0, "
                f"got {self.safe_speed}, {self.quiet_s}"
            )

    @property
    def target_speed(self) -> float:
        return 0.0 if self.mode == "stop" else self.safe_speed


@dataclass(frozen=True)
class FailSafeAction:
    """What the fail-safe asks of the vehicle this frame."""

    engaged: bool
    target_speed: float | None  # None: no override, the cruise controller's own target
    engaged_now: bool  # this frame started an intervention


class FailSafe:
    """A two-state machine (cruising / intervening) driven by the alarm."""

    def __init__(self, config: FailSafeConfig) -> None:
        self.config = config
        self.interventions = 0
        self.engaged_frames = 0
        self._engaged = False
        self._last_alarm_ns: int | None = None

    def update(self, t_ns: int, alarm: bool) -> FailSafeAction:
        """Feed the alarm of one frame; returns the action for the next control step."""
        engaged_now = False
        if alarm:
            self._last_alarm_ns = t_ns
            if not self._engaged:
                self._engaged = True
                self.interventions += 1
                engaged_now = True
        elif (
            self._engaged
            and self._last_alarm_ns is not None
            and t_ns - self._last_alarm_ns >= self.config.quiet_s * 1e9
        ):
            self._engaged = False
        if self._engaged:
            self.engaged_frames += 1
        return FailSafeAction(
            engaged=self._engaged,
            target_speed=self.config.target_speed if self._engaged else None,
            engaged_now=engaged_now,
        )
