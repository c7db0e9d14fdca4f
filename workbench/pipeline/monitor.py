"""Building the online monitor of ``workbench simulate --monitor``: scorer + calibrated
threshold."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.errors import UsageError
from workbench.evaluation.calibration import calibrated_threshold as lookup_threshold
from workbench.evaluation.protocols import DEFAULT_PROTOCOL
from workbench.io.tables import load_thresholds
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.online import MonitorConfig, OnlineMonitor
from workbench.scoring.registry import parse_scorer_spec

# Online alarms use the trailing one-second window maximum of raw scores: the corrected
# protocol's aggregation, so its thresholds are the ones that mean the same thing online.
CALIBRATION_PROTOCOL = DEFAULT_PROTOCOL


def calibrated_threshold(
    results_dir: str | Path, label: str, confidence: float, benchmark: str | None = None
) -> tuple[float, str]:
    """(threshold, benchmark) of scorer ``label`` at ``confidence`` from an evaluation folder,
    chosen as the viewer chooses (:func:`workbench.evaluation.calibration.calibrated_threshold`).

    Without ``benchmark`` the table must hold exactly one benchmark for this scorer.
    """
    table = load_thresholds(results_dir)
    found = lookup_threshold(table, label, confidence, benchmark=benchmark, where=str(results_dir))
    return found.value, found.benchmark


def build_monitor(
    scorer: str,
    calibration: str | Path,
    confidence: float = 0.999,
    *,
    benchmark: str | None = None,
    failsafe: str | None = None,
    safe_speed: float = 3.0,
    quiet_s: float = 2.0,
) -> OnlineMonitor:
    """An :class:`OnlineMonitor` for ``scorer`` (``NAME[:k=v,...]``) with the threshold that
    ``calibration`` (a results folder of ``workbench evaluate``) holds for its label."""
    spec = parse_scorer_spec(scorer)
    label = spec.output_labels()[spec.outputs[0]]
    threshold, chosen = calibrated_threshold(calibration, label, confidence, benchmark)
    config = MonitorConfig(
        threshold=threshold,
        confidence=confidence,
        failsafe=FailSafeConfig(failsafe, safe_speed=safe_speed, quiet_s=quiet_s)
        if failsafe
        else None,
        calibration={
            "results": str(calibration),
            "benchmark": chosen,
            "protocol": CALIBRATION_PROTOCOL,
            "scorer": scorer,
        },
    )
    return OnlineMonitor(spec.build(), label, config)


@dataclass(frozen=True)
class MonitorOptions:
    """The online-monitor options that ``simulate`` and ``study failsafe`` share.

    Attributes:
        scorer: the monitor's scorer, ``NAME[:k=v,...]``; None: no monitor.
        calibration: the ``workbench evaluate`` results folder with the scorer's thresholds.
        confidence: confidence level of the threshold.
        benchmark: which benchmark's threshold (needed when the folder has several).
        failsafe: what the fail-safe does on an alarm (``slow``, ``stop``); None: only monitor.
        safe_speed: speed while the fail-safe is engaged in ``slow`` mode, m/s.
        quiet_s: seconds without an alarm before the fail-safe releases.

    Raises:
        UsageError: a scorer without a calibration folder, or calibration or fail-safe options
            without a scorer.
    """

    scorer: str | None = None
    calibration: Path | None = None
    confidence: float = 0.999
    benchmark: str | None = None
    failsafe: str | None = None
    safe_speed: float = 3.0
    quiet_s: float = 2.0

    def __post_init__(self) -> None:
        if self.scorer is None:
            if self.calibration is not None or self.failsafe is not None:
                raise UsageError("--calibration and --failsafe go with --monitor SCORER")
        elif self.calibration is None:
            raise UsageError(
                "--monitor needs --calibration RESULTS_DIR (thresholds from `workbench evaluate`)"
            )

    @property
    def enabled(self) -> bool:
        return self.scorer is not None

    def build(self) -> OnlineMonitor:
        """A fresh monitor (scorer state, alarm, fail-safe) for one run."""
        if self.scorer is None or self.calibration is None:
            raise UsageError("no monitor: give --monitor SCORER and --calibration RESULTS_DIR")
        return build_monitor(
            self.scorer,
            self.calibration,
            self.confidence,
            benchmark=self.benchmark,
            failsafe=self.failsafe,
            safe_speed=self.safe_speed,
            quiet_s=self.quiet_s,
        )
