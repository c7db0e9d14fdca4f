"""The alarm rule: the maximum score over the last ``window_s`` seconds reaches the threshold.

This is the online form of the corrected protocol's aggregation (the maximum of the raw scores
over one second of simulation time): a frame is in alarm when any frame of the trailing window
``(t - window_s, t]`` scored at or above the threshold (the comparison of evaluation and viewer,
:func:`workbench.evaluation.calibration.raises_alarm`), so an alarm lasts ``window_s`` after the
last alarming frame. Thresholds come from the same Gamma calibration as offline evaluation.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from workbench.errors import ConfigError
from workbench.evaluation.calibration import raises_alarm


@dataclass(frozen=True)
class AlarmState:
    """The monitor's verdict for one frame."""

    window_max: float
    alarm: bool
    raised: bool  # this frame turned the alarm on (a false -> true edge)


class WindowMaxAlarm:
    """Streaming trailing-window maximum with an alarm threshold (higher score = more uncertain).

    Args:
        threshold: the calibrated threshold; the alarm is ``window_max >= threshold``.
        window_s: length of the trailing window in seconds of simulation time.
    """

    def __init__(self, threshold: float, window_s: float = 1.0) -> None:
        if not np.isfinite(threshold) or threshold < 0:
            raise ConfigError(f"alarm threshold must be finite and >= 0, got {threshold}")
        if window_s <= 0:
            raise ConfigError(f"alarm window must be > 0 s, got {window_s}")
        self.threshold = float(threshold)
        self.window_ns = int(round(window_s * 1e9))
        self._window: deque[tuple[int, float]] = deque()  # (t_ns, score), scores decreasing
        self._alarm = False

    def reset(self) -> None:
        self._window.clear()
        self._alarm = False

    def update(self, t_ns: int, score: float) -> AlarmState:
        """Feed one frame's score (frames in time order); returns the state after it."""
        score = float(score)
        # A monotonic deque: drop smaller scores that can never be the maximum again.
        while self._window and self._window[-1][1] <= score:
            self._window.pop()
        self._window.append((int(t_ns), score))
        while self._window[0][0] <= t_ns - self.window_ns:
            self._window.popleft()
        window_max = self._window[0][1]
        alarm = raises_alarm(window_max, self.threshold)
        raised = alarm and not self._alarm
        self._alarm = alarm
        return AlarmState(window_max=window_max, alarm=alarm, raised=raised)


def alarm_series(
    t_ns: np.ndarray, scores: np.ndarray, threshold: float, window_s: float = 1.0
) -> np.ndarray:
    """Vectorised form of :class:`WindowMaxAlarm` over a whole run.

    Args:
        t_ns: ``(n,)`` increasing frame timestamps.
        scores: ``(n,)`` per-frame scores.
        threshold: alarm threshold.
        window_s: trailing window, seconds.

    Returns:
        ``(n,)`` bool: frame ``i`` is in alarm when some frame ``j <= i`` with
        ``t[j] > t[i] - window`` scored at or above ``threshold``.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    above = raises_alarm(np.asarray(scores, dtype=float), threshold)
    if not above.any():
        return np.zeros(len(t_ns), dtype=bool)
    # time of the latest alarming frame at or before each frame
    idx = np.where(above, np.arange(len(t_ns)), -1)
    latest = np.maximum.accumulate(idx)
    window_ns = int(round(window_s * 1e9))
    return (latest >= 0) & (t_ns[np.maximum(latest, 0)] > t_ns - window_ns)
