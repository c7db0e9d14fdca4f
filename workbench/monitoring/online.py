"""The online monitor: a scorer in the closed loop, its alarm, and the fail-safe acting on it.

Plugged into :func:`workbench.sim.episode.run_episode` as a step monitor. Every frame it scores
the camera image with the same scorer code as offline scoring (batch of one), feeds the score to
the trailing one-second window-max alarm, and, with a fail-safe, asks the loop for a lower
target speed (and, in a handover, for the fallback controller's steering) while it is engaged;
the release rule (:mod:`workbench.monitoring.failsafe`) compares the same window maximum with
the lower release threshold. Into the run's log (through the run's recorder, the MCAP
one of ``workbench.io.episode_log``) it writes:

- ``/uncertainty/<label>``: the score, with ``threshold``, ``window_max`` and ``alarm`` (so a
  monitored log can be evaluated offline like any derived log);
- ``/monitor/alarm`` and ``/monitor/failsafe`` (``workbench.Flag``): alarm and intervention state;
- a ``monitor`` metadata record: scorer, thresholds and where they came from, fail-safe config,
  alarms, interventions, distances, and the per-frame latency percentiles.

The run's trace (times, scores, window maxima, alarms, engaged flags) stays in memory as
:attr:`OnlineMonitor.trace` for the fail-safe study (lead times, false-alarm rates).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from workbench.errors import ConfigError, SettingError
from workbench.monitoring.alarm import WindowMaxAlarm
from workbench.monitoring.failsafe import FailSafe, FailSafeConfig

ALARM_TOPIC = "/monitor/alarm"
FAILSAFE_TOPIC = "/monitor/failsafe"
MONITOR_METADATA = "monitor"


@dataclass(frozen=True)
class MonitorConfig:
    """How the online monitor decides.

    Attributes:
        threshold: calibrated alarm (engage) threshold (Gamma or conformal calibration).
        confidence: the confidence level the threshold was fitted at (for the record).
        window_s: trailing window of the alarm rule, seconds (the protocol's one-second window).
        failsafe: what to do on an alarm, or None to only monitor.
        calibration: where the threshold came from (results folder, benchmark), for the record.
        release_threshold: the fail-safe releases only while the window maximum is below this
            (at most ``threshold``); None: ``threshold`` (no hysteresis).
        release_confidence: the confidence level of ``release_threshold`` (for the record).
    """

    threshold: float
    confidence: float | None = None
    window_s: float = 1.0
    failsafe: FailSafeConfig | None = None
    calibration: dict[str, Any] = field(default_factory=dict)
    release_threshold: float | None = None
    release_confidence: float | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.threshold) or self.threshold < 0:
            raise ConfigError(f"monitor threshold must be finite and >= 0, got {self.threshold}")
        release = self.release_threshold
        if release is not None and not (np.isfinite(release) and 0 <= release <= self.threshold):
            raise SettingError(
                ("release_confidence", "confidence"),
                f"monitor release threshold must be finite, >= 0 and at most the engage "
                f"threshold {self.threshold:.6g}, got {release}"
                " (give a {release_confidence} lower than {confidence})",
            )

    @property
    def release(self) -> float:
        """The release threshold in force."""
        return self.threshold if self.release_threshold is None else self.release_threshold


@dataclass
class MonitorReport:
    """What one monitored run did."""

    label: str
    frames: int = 0
    alarms: int = 0  # alarm onsets (false -> true edges)
    alarm_frames: int = 0
    interventions: int = 0
    intervention_s: float = 0.0  # time spent with the fail-safe engaged
    stranded: bool = False  # the stop mode held longer than max_stop_s and ended the run
    distance_m: float = 0.0  # driven in the run
    autonomous_m: float = 0.0  # driven with the fail-safe disengaged (the network in charge)
    time_to_safe_s: list[float] = field(default_factory=list)  # per intervention that got there
    latency_ms_p50: float = float("nan")
    latency_ms_p99: float = float("nan")
    latency_ms_max: float = float("nan")
    frame_period_ms: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _Trace:
    """Per-frame record of a run, kept for the fail-safe study."""

    def __init__(self) -> None:
        self.t_ns: list[int] = []
        self.score: list[float] = []
        self.window_max: list[float] = []
        self.alarm: list[bool] = []
        self.engaged: list[bool] = []
        self.intensity: list[float] = []  # the condition intensity in force (/sim/condition)

    def add(
        self, t_ns: int, score: float, window_max: float, alarm: bool, engaged: bool,
        intensity: float = 0.0,
    ) -> None:  # fmt: skip
        self.intensity.append(intensity)
        self.t_ns.append(t_ns)
        self.score.append(score)
        self.window_max.append(window_max)
        self.alarm.append(alarm)
        self.engaged.append(engaged)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t_ns": np.asarray(self.t_ns, dtype=np.int64),
            "score": np.asarray(self.score, dtype=float),
            "window_max": np.asarray(self.window_max, dtype=float),
            "alarm": np.asarray(self.alarm, dtype=bool),
            "engaged": np.asarray(self.engaged, dtype=bool),
            "intensity": np.asarray(self.intensity, dtype=float),
        }


class OnlineMonitor:
    """A :class:`~workbench.sim.episode.StepMonitor` around one scorer.

    Args:
        scorer: a built scorer (:class:`workbench.scoring.base.Scorer`); its main output is used.
        label: channel label of its score (``/uncertainty/<label>``).
        config: thresholds, window and fail-safe.
    """

    def __init__(self, scorer: Any, label: str, config: MonitorConfig) -> None:
        self.scorer = scorer
        self.label = label
        self.config = config
        self._output = scorer.outputs[0]
        self._alarm = WindowMaxAlarm(config.threshold, config.window_s)
        self._failsafe = FailSafe(config.failsafe) if config.failsafe else None
        self._trigger: Any = None
        self._fallback: Any = None
        self._log: Any = None
        self._latencies: list[float] = []
        self._trace = _Trace()
        self._dt = 0.05
        self._engaged_ns: int | None = None  # start of an intervention not yet made safe
        self.report = MonitorReport(label=label)

    @property
    def trace(self) -> dict[str, np.ndarray]:
        """The last run's per-frame ``t_ns``, ``score``, ``window_max``, ``alarm``, ``engaged``
        and the condition ``intensity``."""
        return self._trace.arrays()

    # -- StepMonitor --------------------------------------------------------------------------

    def start(self, spec: Any, recorder: Any) -> None:
        from workbench.monitoring.fallback import make_fallback
        from workbench.monitoring.trigger import make_trigger

        self.scorer.reset()
        self._alarm.reset()
        failsafe = self.config.failsafe
        self._failsafe = FailSafe(failsafe) if failsafe else None
        self._trigger = make_trigger(failsafe, self.config.release) if failsafe else None
        if self._trigger is not None:
            self._trigger.reset(spec)
        self._fallback = None
        if failsafe is not None and failsafe.mode == "handover":
            self._fallback = make_fallback(failsafe.fallback, spec)
            self._fallback.reset(spec.seed)
        self._log = recorder  # None when the run is not recorded
        self._latencies = []
        self._trace = _Trace()
        self._dt = 1.0 / float(spec.fps)
        self._engaged_ns = None
        self.report = MonitorReport(label=self.label, frame_period_ms=1000.0 / float(spec.fps))

    def on_step(self, obs: Any, steering: float) -> Any:
        if obs.image is None:
            raise ConfigError(
                "the online monitor needs camera frames: run the simulator with rendering on"
            )
        started = time.perf_counter()
        result = self.scorer.score(obs.image[None])[self._output]
        score = float(result.score[0])
        state = self._alarm.update(obs.t_ns, score)
        action = None
        if self._failsafe is not None:
            engage, quiet = self._trigger.signals(obs, state, self._failsafe.engaged)
            action = self._failsafe.update(obs.t_ns, engage, quiet)
        self._latencies.append((time.perf_counter() - started) * 1000.0)
        self._tally(obs, score, state, action)
        self._record(obs, score, state, action, result)
        return self._command(obs, action)

    def _tally(self, obs: Any, score: float, state: Any, action: Any) -> None:
        engaged = action is not None and action.engaged
        report = self.report
        report.frames += 1
        report.alarms += int(state.raised)
        report.alarm_frames += int(state.alarm)
        step = float(obs.speed) * self._dt
        report.distance_m += step
        report.autonomous_m += 0.0 if engaged else step
        intensity = float(getattr(obs, "intensity", 0.0))
        self._trace.add(obs.t_ns, score, float(state.window_max), state.alarm, engaged, intensity)
        if action is None:
            return
        if action.engaged_now:
            self._engaged_ns = obs.t_ns
        if not engaged:
            self._engaged_ns = None
        elif self._engaged_ns is not None and obs.speed <= self.config.failsafe.safe_below:
            report.time_to_safe_s.append((obs.t_ns - self._engaged_ns) / 1e9)
            self._engaged_ns = None

    def _record(self, obs: Any, score: float, state: Any, action: Any, result: Any) -> None:
        if self._log is None:
            return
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

    def _command(self, obs: Any, action: Any) -> Any:
        from workbench.sim.observation import Command

        # the fallback sees every frame (hot standby: its lane estimate is current when it is
        # handed the wheel)
        fallback = self._fallback.act(obs) if self._fallback is not None else None
        if action is None or not action.engaged:
            return None
        if action.stranded:
            self.report.stranded = True
        return Command(target_speed=action.target_speed, steering=fallback, end_run=action.stranded)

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
                    "release_threshold": self.config.release,
                    "release_confidence": self.config.release_confidence,
                    "window_s": self.config.window_s,
                    "failsafe": asdict(self.config.failsafe) if self.config.failsafe else None,
                    "calibration": self.config.calibration,
                    **report.to_dict(),
                },
            )
