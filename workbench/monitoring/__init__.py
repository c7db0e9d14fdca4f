"""Online monitoring: score every frame while the car drives, raise an alarm when the
one-second window maximum crosses the calibrated threshold, and (optionally) act on it with a
fail-safe. The same scorer code runs online and offline."""

from __future__ import annotations

from workbench.monitoring.alarm import WindowMaxAlarm, alarm_series
from workbench.monitoring.failsafe import FailSafe, FailSafeConfig

__all__ = ["FailSafe", "FailSafeConfig", "WindowMaxAlarm", "alarm_series"]
