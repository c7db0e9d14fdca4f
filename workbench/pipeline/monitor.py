"""Building the online monitor of ``workbench simulate --monitor``: scorer + calibrated threshold."""

from __future__ import annotations

from pathlib import Path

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
        failsafe=FailSafeConfig(failsafe, safe_speed=safe_speed, quiet_s=quiet_s) if failsafe else None,
        calibration={"results": str(calibration), "benchmark": chosen, "protocol": CALIBRATION_PROTOCOL, "scorer": scorer},
    )
    return OnlineMonitor(spec.build(), label, config)
