"""The online monitor: a scorer in the closed loop, its alarm, and the fail-safe acting on it.

Plugged into :func:`workbench.sim.episode.run_episode` as a step monitor. Every frame it scores
the camera image with the same scorer code as offline scoring (batch of one), feeds the score to
the trailing one-second window-max alarm, and, with a fail-safe, asks the loop for a lower
target speed while the alarm is on. Into the run's log (through the run's recorder, the MCAP
one of ``workbench.io.episode_log``) it writes:

- ``/uncertainty/<label>``: the score, with ``threshold``, ``window_max`` and ``alarm`` (so a
  monitored log can be evaluated offline like any derived log);
- ``/monitor/alarm`` and ``/monitor/failsafe`` (``workbench.Flag``): alarm and intervention state;
- a ``monitor`` metadata record: scorer, threshold and where it came from, fail-safe config,
  alarms, interventions, and the per-frame latency percentiles.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from workbench.errors import ConfigError
from workbench.monitoring.alarm import WindowMaxAlarm
from workbench.monitoring.failsafe import FailSafe, FailSafeConfig

ALARM_TOPIC = "/monitor/alarm"
FAILSAFE_TOPIC = "/monitor/failsafe"
MONITOR_METADATA = "monitor"


@dataclass(frozen=True)
class MonitorConfig:
    """How the online monitor decides.

    Attributes:
        threshold: calibrated alarm threshold (from the Gamma calibration).
        confidence: the confidence level the threshold was fitted at (for the record).
        window_s: trailing window of the alarm rule, seconds (the protocol's one-second window).
        failsafe: what to do on an alarm, or None to only monitor.
        calibration: where the threshold came from (results folder, benchmark), for the record.
    """

    threshold: float
    confidence: float | None = None
    window_s: float = 1.0
    failsafe: FailSafeConfig | None = None
    calibration: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not np.isfinite(self.threshold) or self.threshold < 0:
            raise ConfigError(f"monitor threshold must be finite and >= 0, got {self.threshold}")


@dataclass
class MonitorReport:
    """What one monitored run did."""

    label: str
    frames: int = 0
    alarms: int = 0  # alarm onsets (false -> true edges)
    alarm_frames: int = 0
    interventions: int = 0
    intervention_s: float = 0.0  # time spent with the fail-safe engaged
    latency_ms_p50: float = float("nan")
    latency_ms_p99: float = float("nan")
    latency_ms_max: float = float("nan")
    frame_period_ms: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class OnlineMonitor:
    """A :class:`~workbench.sim.episode.StepMonitor` around one scorer.

    Args:
        scorer: a built scorer (:class:`workbench.scoring.base.Scorer`); its main output is used.
        label: channel label of its score (``/uncertainty/<label>``).
        config: threshold, window and fail-safe.
    """

    def __init__(self, scorer: Any, label: str, config: MonitorConfig) -> None:
        self.scorer = scorer
        self.label = label
        self.config = config
        self._output = scorer.outputs[0]
        self._alarm = WindowMaxAlarm(config.threshold, config.window_s)
        self._failsafe = FailSafe(config.failsafe) if config.failsafe else None
        self._log: Any = None
        self._latencies: list[float] = []
        self.report = MonitorReport(label=label)

    # -- StepMonitor --------------------------------------------------------------------------

    def start(self, spec: Any, recorder: Any) -> None:
        self.scorer.reset()
        self._alarm.reset()
        self._failsafe = FailSafe(self.config.failsafe) if self.config.failsafe else None
        self._log = recorder  # None when the run is not recorded
        self._latencies = []
        self.report = MonitorReport(label=self.label, frame_period_ms=1000.0 / float(spec.fps))

    def on_step(self, obs: Any, steering: float) -> Any:
        from workbench.sim.observation import Command

        if obs.image is None:
            raise ConfigError(
                "the online monitor needs camera frames: run the simulator with rendering on"
            )
        started = time.perf_counter()
        result = self.scorer.score(obs.image[None])[self._output]
        score = float(result.score[0])
        state = self._alarm.update(obs.t_ns, score)
        action = self._failsafe.update(obs.t_ns, state.alarm) if self._failsafe else None
        self._latencies.append((time.perf_counter() - started) * 1000.0)

        report = self.report
        report.frames += 1
        report.alarms += int(state.raised)
        report.alarm_frames += int(state.alarm)
        if self._log is not None:
            extra: dict[str, Any] = {}
            if result.mean is not None:
                extra["mean"] = float(result.mean[0])
            self._log.score(
                self.label,
                obs.t_ns,
                score,
                threshold=self.config.threshold,
                window_max=state.window_max,
                alarm=state.alarm,
                **extra,
            )
            self._log.flag(ALARM_TOPIC, obs.t_ns, state.alarm)
            if action is not None:
                self._log.flag(FAILSAFE_TOPIC, obs.t_ns, action.engaged)
        if action is not None and action.target_speed is not None:
            return Command(target_speed=action.target_speed)
        return None

    def finish(self) -> None:
        report = self.report
        if self._failsafe is not None:
            report.interventions = self._failsafe.interventions
            report.intervention_s = self._failsafe.engaged_frames * report.frame_period_ms / 1000.0
        if self._latencies:
            values = np.asarray(self._latencies)
            report.latency_ms_p50 = float(np.percentile(values, 50))
            report.latency_ms_p99 = float(np.percentile(values, 99))
            report.latency_ms_max = float(values.max())
        if self._log is not None:
            self._log.metadata(
                MONITOR_METADATA,
                {
                    "label": self.label,
                    "scorer": getattr(self.scorer, "name", ""),
                    "threshold": self.config.threshold,
                    "confidence": self.config.confidence,
                    "window_s": self.config.window_s,
                    "failsafe": asdict(self.config.failsafe) if self.config.failsafe else None,
                    "calibration": self.config.calibration,
                    **report.to_dict(),
                },
            )
