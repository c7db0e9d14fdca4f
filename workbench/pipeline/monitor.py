"""Building the online monitor of ``workbench simulate --monitor``: scorer + calibrated threshold."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from workbench.errors import CalibrationError
from workbench.evaluation.thresholds import threshold_for
from workbench.io.tables import load_thresholds
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.online import MonitorConfig, OnlineMonitor
from workbench.scoring.registry import parse_scorer_spec

# Online alarms use the trailing one-second window maximum of raw scores: the corrected
# protocol's aggregation, so its thresholds are the ones that mean the same thing online.
CALIBRATION_PROTOCOL = "workbench"


def calibrated_threshold(results_dir: str | Path, label: str, confidence: float, benchmark: str | None = None) -> tuple[float, str]:
    """(threshold, benchmark) of scorer ``label`` at ``confidence`` from an evaluation folder.

    Without ``benchmark`` the table must hold exactly one benchmark for this scorer.
    """
    table = load_thresholds(results_dir)
    if "protocol" in table.columns and (table["protocol"] == CALIBRATION_PROTOCOL).any():
        table = table.filter(pl.col("protocol") == CALIBRATION_PROTOCOL)
    if "aggregation" in table.columns and (table["aggregation"] == "max").any():
        table = table.filter(pl.col("aggregation") == "max")
    if benchmark is None:
        benchmarks = sorted(table.filter(pl.col("scorer") == label)["benchmark"].unique().to_list())
        if len(benchmarks) != 1:
            raise CalibrationError(
                f"{results_dir}: scorer '{label}' is calibrated for benchmarks {benchmarks or 'none'}; "
                "choose one with --calibration-benchmark"
            )
        benchmark = benchmarks[0]
    return threshold_for(table, label, benchmark, confidence), benchmark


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
