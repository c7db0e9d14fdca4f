"""The fail-safe study: the same runs with and without the monitor's fail-safe in the loop.

For every run of a campaign it records the run as it is (the baseline; resumed like any
campaign) and again with an online monitor whose alarms slow the car down or stop it. The table
says, per run, the failures without and with the fail-safe, the interventions (in nominal runs:
false alarms that cost time), the progress and frames each run needed, and the monitor's
per-frame latency against the frame period.

Layout of a study folder (:func:`arm_dir`, :func:`study_log_path`, :func:`study_table_path`):
``baseline/<run>.mcap`` (without the fail-safe), ``failsafe/<run>.mcap`` (with it) and
``failsafe.parquet`` (the table).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from workbench.io.channels import EPISODE_METADATA
from workbench.io.tables import write_table
from workbench.monitoring.online import OnlineMonitor
from workbench.pipeline.campaign import RunSpec
from workbench.pipeline.info import log_info
from workbench.pipeline.simulate import RunResult, campaign_log_path, simulate, simulate_campaign
from workbench.progress import progress_bar
from workbench.sim.drivers import Driver

STUDY_TABLE = "failsafe"
BASELINE = "baseline"  # the runs as they are
FAILSAFE = "failsafe"  # the same runs with the monitor's fail-safe in the loop
ARMS = (BASELINE, FAILSAFE)


def arm_dir(out_dir: str | Path, arm: str) -> Path:
    """The folder of one arm (:data:`ARMS`) of the study in ``out_dir``: a campaign folder."""
    if arm not in ARMS:
        raise ValueError(f"fail-safe study: arm must be one of {', '.join(ARMS)}, got '{arm}'")
    return Path(out_dir) / arm


def study_log_path(out_dir: str | Path, arm: str, run_name: str) -> Path:
    """The log of run ``run_name`` in arm ``arm`` of the study in ``out_dir``."""
    return campaign_log_path(arm_dir(out_dir, arm), run_name)


def study_table_path(out_dir: str | Path) -> Path:
    """The study's table: ``out_dir/failsafe.parquet``."""
    return Path(out_dir) / f"{STUDY_TABLE}.parquet"


@dataclass(frozen=True)
class FailSafeStudy:
    """The per-run table and where the logs are."""

    table: pl.DataFrame
    out_dir: Path
    seconds: float

    @property
    def table_path(self) -> Path:
        """The Parquet file of :attr:`table`."""
        return study_table_path(self.out_dir)

    def totals(self) -> pl.DataFrame:
        """Per role: runs, failures without and with, prevented, interventions, latency."""
        return (
            self.table.group_by("role", maintain_order=True)
            .agg(
                pl.len().alias("runs"),
                pl.col("failures_without").sum(),
                pl.col("failures_with").sum(),
                pl.col("prevented").sum(),
                pl.col("new_failures").sum(),
                pl.col("interventions").sum(),
                pl.col("intervention_s").sum(),
                pl.col("latency_ms_p50").median(),
                pl.col("latency_ms_p99").max(),
                pl.col("frame_period_ms").first(),
            )
            .sort("role")
        )


def _baseline_outcome(path: Path) -> tuple[int, float, int]:
    """(off-track onsets, laps covered, frames) of a recorded baseline log."""
    summary = log_info(path)
    episode = summary.other_metadata.get(EPISODE_METADATA, {})
    return summary.failures, float(episode.get("laps", "nan")), summary.frames


def _record_baselines(
    runs: Sequence[RunSpec],
    out_dir: Path,
    driver_for: Callable[[RunSpec], Driver] | None,
    quiet: bool,
) -> None:
    if driver_for is None:  # resumed like any campaign
        simulate_campaign(runs, arm_dir(out_dir, BASELINE), quiet=quiet)
        return
    # custom drivers have no checkpoint hash to resume by: record the baselines afresh
    for run in runs:
        simulate(run, study_log_path(out_dir, BASELINE, run.name), driver=driver_for(run))


def _row(run: RunSpec, out_dir: Path, result: RunResult, monitor: OnlineMonitor) -> dict[str, Any]:
    """One run's line of the table: the baseline log against the run with the fail-safe."""
    without, laps_without, frames_without = _baseline_outcome(
        study_log_path(out_dir, BASELINE, run.name)
    )
    episode = result.episode
    assert episode is not None
    report = monitor.report
    return {
        "simulation": run.name,
        "benchmark": run.benchmark,
        "role": run.role,
        "condition": run.episode.condition,
        "driver": run.driver,
        "failures_without": without,
        "failures_with": episode.failures,
        "prevented": max(0, without - episode.failures),
        "new_failures": max(0, episode.failures - without),
        "interventions": report.interventions,
        "alarms": report.alarms,
        "intervention_s": report.intervention_s,
        "laps_without": laps_without,
        "laps_with": episode.laps,
        "frames_without": frames_without,
        "frames_with": episode.frames,
        "latency_ms_p50": report.latency_ms_p50,
        "latency_ms_p99": report.latency_ms_p99,
        "frame_period_ms": report.frame_period_ms,
        "threshold": monitor.config.threshold,
        "monitor": monitor.label,
    }


def failsafe_study(
    runs: Sequence[RunSpec],
    make_monitor: Callable[[], OnlineMonitor],
    out_dir: str | Path,
    *,
    driver_for: Callable[[RunSpec], Driver] | None = None,
    quiet: bool = False,
) -> FailSafeStudy:
    """Record every run without and with the fail-safe; tabulate what changed.

    Args:
        runs: the campaign's runs (``workbench.pipeline.campaign.load_campaign``).
        make_monitor: builds a fresh :class:`OnlineMonitor` (with a fail-safe) for one run.
        out_dir: the study folder (layout: the module docstring).
        driver_for: a driver for a run instead of the one the run names (custom drivers).
        quiet: no progress bars.
    """
    out_dir = Path(out_dir)
    started = time.perf_counter()
    _record_baselines(runs, out_dir, driver_for, quiet)
    rows = []
    with progress_bar(len(runs), "fail-safe runs", quiet=quiet) as advance:
        for run in runs:
            monitor = make_monitor()
            driver = driver_for(run) if driver_for is not None else None
            out = study_log_path(out_dir, FAILSAFE, run.name)
            result = simulate(run, out, driver=driver, monitors=[monitor], quiet=True)
            rows.append(_row(run, out_dir, result, monitor))
            advance(1)
    table = pl.DataFrame(rows)
    write_table(table, study_table_path(out_dir))
    return FailSafeStudy(table=table, out_dir=out_dir, seconds=time.perf_counter() - started)
