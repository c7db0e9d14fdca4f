"""Building the online monitor of ``workbench simulate --monitor`` and ``study failsafe``: scorer,
calibrated engage and release thresholds, fail-safe."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.errors import CalibrationError, SettingError
from workbench.evaluation.calibration import (
    METHODS,
    CalibratedThreshold,
    calibrated_threshold,
    windows_needed,
)
from workbench.evaluation.protocols import DEFAULT_PROTOCOL
from workbench.io.tables import load_thresholds
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.online import MonitorConfig, OnlineMonitor
from workbench.scoring.registry import parse_scorer_spec

# Online alarms use the trailing one-second window maximum of raw scores: the corrected
# protocol's aggregation, so its thresholds are the ones that mean the same thing online.
CALIBRATION_PROTOCOL = DEFAULT_PROTOCOL


def results_threshold(
    results_dir: str | Path,
    label: str,
    confidence: float,
    benchmark: str | None = None,
    method: str = "gamma",
) -> CalibratedThreshold:
    """The threshold of scorer ``label`` at ``confidence`` in an evaluation results folder,
    chosen as the viewer chooses (:func:`workbench.evaluation.calibration.calibrated_threshold`,
    the one lookup), and usable online (a defined value).

    Without ``benchmark`` the table must hold exactly one benchmark for this scorer.

    Raises:
        CalibrationError: no such threshold, or a conformal one that is undefined (too few
            nominal windows for ``confidence``).
    """
    table = load_thresholds(results_dir)
    found = calibrated_threshold(
        table, label, confidence, benchmark=benchmark, where=str(results_dir), method=method
    )
    if found.value == float("inf"):
        raise CalibrationError(
            f"{results_dir}: the conformal threshold of '{label}' at confidence {confidence} is "
            f"undefined: the calibration has fewer than the {windows_needed(confidence)} nominal "
            "windows the rank ceil((n+1)(1-alpha)) needs; record more nominal driving or choose "
            "a lower --confidence"
        )
    return found


def nominal_simulations(
    results_dir: str | Path, label: str, benchmark: str, confidence: float
) -> list[str]:
    """The nominal simulations that calibrated ``label`` for ``benchmark`` (empty when the
    table does not say)."""
    table = load_thresholds(results_dir)
    if "nominal_simulations" not in table.columns:
        return []
    rows = table.filter(
        (table["scorer"] == label)
        & (table["benchmark"] == benchmark)
        & ((table["confidence"] - confidence).abs() < 1e-12)
    )
    return sorted({name for names in rows["nominal_simulations"].to_list() for name in names})


@dataclass(frozen=True)
class MonitorOptions:
    """The online-monitor options that ``simulate`` and ``study failsafe`` share.

    Attributes:
        scorer: the monitor's scorer, ``NAME[:k=v,...]``; None: no monitor.
        calibration: the ``workbench evaluate`` results folder with the scorer's thresholds.
        confidence: confidence level of the engage threshold.
        benchmark: which benchmark's threshold (needed when the folder has several).
        failsafe: what the fail-safe does (``slow``, ``stop``, ``handover``); None: only monitor.
        safe_speed: speed while the fail-safe is engaged in ``slow`` and ``handover``, m/s.
        quiet_s: seconds the window maximum must stay below the release threshold.
        release_confidence: confidence level of the release threshold (lower than
            ``confidence``: hysteresis); None: the engage threshold releases too.
        min_hold_s: shortest intervention, seconds.
        max_stop_s: ``stop`` mode: seconds engaged after which the run ends stranded.
        fallback: ``handover`` mode: ``lanekeeper`` (camera only) or ``expert`` (privileged).
        method: calibration method, ``gamma`` or ``conformal``.
        trigger: what engages the fail-safe: ``monitor``, ``condition`` or ``random``
            (:mod:`workbench.monitoring.trigger`).
        condition_level: ``condition`` trigger: the intensity it engages at (None: the study's
            default).
        handover_share: ``random`` trigger: the share of the time it is to be engaged.

    Raises:
        SettingError: a scorer without a calibration folder, calibration or fail-safe options
            without a scorer, or a release confidence above the engage confidence.
    """

    scorer: str | None = None
    calibration: Path | None = None
    confidence: float = 0.999
    benchmark: str | None = None
    failsafe: str | None = None
    safe_speed: float = 3.0
    quiet_s: float = 2.0
    release_confidence: float | None = None
    min_hold_s: float = 3.0
    max_stop_s: float | None = 30.0
    fallback: str = "lanekeeper"
    method: str = "gamma"
    trigger: str = "monitor"
    condition_level: float | None = None
    handover_share: float | None = None

    def __post_init__(self) -> None:
        for setting, level in (
            ("confidence", self.confidence),
            ("release_confidence", self.release_confidence),
        ):
            if level is not None and not 0 < level < 1:
                raise SettingError(
                    setting, f"{{{setting}}} must be between 0 and 1 (exclusive), got {level:g}"
                )
        if self.scorer is None:
            if self.calibration is not None or self.failsafe is not None:
                raise SettingError(
                    ("calibration", "failsafe", "scorer"),
                    "{calibration} and {failsafe} go with {scorer} SCORER",
                )
        elif self.calibration is None:
            raise SettingError(
                ("calibration", "scorer"),
                "{scorer} needs {calibration} RESULTS_DIR (thresholds from `workbench evaluate`)",
            )
        if self.method not in METHODS:
            raise SettingError(
                "method", f"{{method}} must be one of {', '.join(METHODS)}, got '{self.method}'"
            )
        if self.release_confidence is not None and self.release_confidence > self.confidence:
            raise SettingError(
                ("release_confidence", "confidence"),
                f"{{release_confidence}} {self.release_confidence} must not exceed {{confidence}} "
                f"{self.confidence} (the release threshold is the lower one)",
            )
        if self.failsafe is not None:
            self.failsafe_config()  # validates the mode and its settings now

    @property
    def enabled(self) -> bool:
        return self.scorer is not None

    def check_cruise(self, speed: float) -> None:
        """A fail-safe that slows the car (``slow``, ``handover``) needs a safe speed below the
        run's cruise speed: at or above it, engaging would change nothing.

        Raises:
            SettingError: ``safe_speed`` at or above ``speed``.
        """
        if self.failsafe in ("slow", "handover") and self.safe_speed >= speed:
            raise SettingError(
                "safe_speed",
                f"{{safe_speed}} {self.safe_speed:g} must be below the cruise speed {speed:g} m/s "
                f"of the run (the {self.failsafe} fail-safe would not slow the car down)",
            )

    def failsafe_config(self) -> FailSafeConfig | None:
        """The fail-safe these options describe (None: only monitor)."""
        if self.failsafe is None:
            return None
        return FailSafeConfig(
            self.failsafe,
            safe_speed=self.safe_speed,
            quiet_s=self.quiet_s,
            min_hold_s=self.min_hold_s,
            max_stop_s=self.max_stop_s,
            fallback=self.fallback,
            trigger=self.trigger,
            condition_level=self.condition_level,
            handover_share=self.handover_share,
        )

    def build(self) -> OnlineMonitor:
        """A fresh monitor (scorer state, alarm, fail-safe) for one run."""
        return self.build_with(self.failsafe_config())

    def build_with(self, failsafe: FailSafeConfig | None) -> OnlineMonitor:
        """A fresh monitor with these thresholds and the fail-safe given (None: only monitor,
        as the study's baseline runs are)."""
        if self.scorer is None or self.calibration is None:
            raise SettingError(
                ("scorer", "calibration"),
                "no monitor: give {scorer} SCORER and {calibration} RESULTS_DIR",
            )
        spec = parse_scorer_spec(self.scorer)
        label = spec.output_labels()[spec.outputs[0]]
        where = self.calibration
        found = results_threshold(where, label, self.confidence, self.benchmark, self.method)
        threshold, chosen = found.value, found.benchmark
        release = None
        if self.release_confidence is not None:
            release = results_threshold(
                where, label, self.release_confidence, chosen, self.method
            ).value
        config = MonitorConfig(
            threshold=threshold,
            confidence=self.confidence,
            failsafe=failsafe,
            release_threshold=release,
            release_confidence=self.release_confidence,
            calibration={
                "results": str(where),
                "benchmark": chosen,
                "protocol": CALIBRATION_PROTOCOL,
                "scorer": self.scorer,
                "method": self.method,
                "nominal_simulations": nominal_simulations(where, label, chosen, self.confidence),
            },
        )
        return OnlineMonitor(spec.build(), label, config)


def build_monitor(
    scorer: str,
    calibration: str | Path,
    confidence: float = 0.999,
    *,
    benchmark: str | None = None,
    failsafe: str | None = None,
    safe_speed: float = 3.0,
    quiet_s: float = 2.0,
    method: str = "gamma",
) -> OnlineMonitor:
    """An :class:`OnlineMonitor` for ``scorer`` (``NAME[:k=v,...]``) with the threshold that
    ``calibration`` (a results folder of ``workbench evaluate``) holds for its label."""
    options = MonitorOptions(
        scorer,
        Path(calibration),
        confidence,
        benchmark,
        failsafe,
        safe_speed,
        quiet_s,
        method=method,
    )
    return options.build()
