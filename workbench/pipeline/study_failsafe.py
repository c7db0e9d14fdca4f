"""The fail-safe study: the same runs with and without the monitor's fail-safe in the loop.

Every run of a campaign is recorded twice with the same spec, so the two runs of a pair share
seed, start point and weather particles: the *baseline* with the monitor only watching (its
alarms give the lead times and, on nominal runs, the false-alarm rate) and the *failsafe* run
with the monitor's fail-safe acting. The per-run table says the failures without and with, the
interventions (in nominal runs: false alarms that cost time or distance), distances, stranded
stops, lead times, the time each intervention needed to make the car safe, and the monitor's
per-frame latency against the frame period; :mod:`workbench.monitoring.failsafe_metrics`
summarises it.

Layout of a study folder (:func:`arm_dir`, :func:`study_log_path`, :func:`study_table_path`):
``baseline/<run>.mcap`` (the monitor watching), ``failsafe/<run>.mcap`` (the fail-safe acting),
``<arm>/<run>.json`` (each run's record, for resuming) and ``failsafe.parquet`` (the table).
The baseline arm may live elsewhere (``baseline_dir``), so that studies of several modes on one
campaign share it. An interrupted study resumes: a run whose record matches its spec, driver,
monitor and fail-safe is not driven again. A run whose baseline never alarms is not driven with
the fail-safe either (it would never engage: the same run; :func:`_never_alarms`).

The fail-safe's trigger (``FailSafeConfig.trigger``, :mod:`workbench.monitoring.trigger`) is the
monitor's alarm or a reference: ``condition`` (the logged intensity reaches a level: by default
the median intensity at the monitor's first alarm in the anomalous baseline runs,
:func:`default_condition_level`) or ``random`` (a given share of the time). Every baseline is
recorded before the first fail-safe run, so the condition level is known when they start.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from workbench.errors import SettingError
from workbench.io.atomic import atomic_output, prepare_target, sha256_file
from workbench.io.tables import write_table
from workbench.monitoring.alarm import alarm_series
from workbench.monitoring.failsafe import FailSafeConfig
from workbench.monitoring.failsafe_metrics import (
    alarm_to_failure,
    false_alarm_windows,
    lead_times,
    summarise,
)
from workbench.monitoring.online import OnlineMonitor
from workbench.pipeline.simulate import _DriverCache, campaign_log_path, recorded_as, simulate
from workbench.progress import progress_bar
from workbench.scoring.registry import parse_scorer_spec
from workbench.sim.campaign import RunSpec
from workbench.sim.drivers import Driver
from workbench.sim.episode import SIMULATOR_VERSION
from workbench.threads import ONLINE_THREADS as DEFAULT_THREADS
from workbench.threads import check_threads

STUDY_TABLE = "failsafe"
BASELINE = "baseline"  # the runs as they are, the monitor watching
FAILSAFE = "failsafe"  # the same runs with the monitor's fail-safe in the loop
ARMS = (BASELINE, FAILSAFE)

MakeMonitor = Callable[[FailSafeConfig | None], OnlineMonitor]
"""Builds a fresh monitor for one run with the fail-safe given (None: watching only)."""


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
    """The per-run rows, their summary, and where the logs are."""

    runs: list[dict[str, Any]]
    summary: dict[str, Any]
    out_dir: Path
    seconds: float
    table: pl.DataFrame = field(repr=False)
    baseline_dir: Path | None = None

    def worst_run(self) -> tuple[dict[str, Any], Path, Path] | None:
        """(row, baseline log, fail-safe log) of the run the fail-safe did worst on: the most
        failures left with it, then the most seconds handed over (its cost); only runs it was
        driven in (the others are their baseline). None when it was driven in no run."""
        driven = [row for row in self.runs if row.get("failsafe_driven")]
        if not driven:
            return None
        row = max(driven, key=lambda r: (r["failures_with"], r["intervention_s"]))
        base_dir = self.baseline_dir or arm_dir(self.out_dir, BASELINE)
        acted = study_log_path(self.out_dir, FAILSAFE, row["simulation"])
        return row, campaign_log_path(base_dir, row["simulation"]), acted

    @property
    def table_path(self) -> Path:
        """The Parquet file of :attr:`table`."""
        return study_table_path(self.out_dir)

    def to_json(self) -> dict[str, Any]:
        """``{"summary": ..., "runs": [...]}``: what ``study failsafe --json`` prints (NaN and
        infinities as null, so that it is strict JSON)."""
        return _json_safe({"summary": self.summary, "runs": self.runs})

    def totals(self) -> pl.DataFrame:
        """Per role: runs, failures without and with, prevented, caused, interventions,
        distance, stranded runs and latency."""
        return (
            self.table.group_by("role", maintain_order=True)
            .agg(
                pl.len().alias("runs"),
                pl.col("failures_without").sum(),
                pl.col("failures_with").sum(),
                pl.col("prevented").sum(),
                pl.col("caused").sum(),
                pl.col("interventions").sum(),
                pl.col("intervention_s").sum(),
                (pl.col("distance_m").sum() / 1000.0).alias("km"),
                pl.col("stranded").sum(),
                pl.col("latency_ms_p50").median(),
                pl.col("latency_ms_p99").max(),
                pl.col("frame_period_ms").first(),
            )
            .sort("role")
        )


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _model_hashes(run: RunSpec, scorer: str | None) -> dict[str, str]:
    """sha256 of the driver's checkpoint(s) and of the monitor's model files: a model replaced
    at the same path must not reuse the old model's records (as ``score`` keys its outputs)."""
    hashes = {}
    if not run.is_expert and run.driver_path is not None:
        from workbench.models.driving import driver_sha256

        with contextlib.suppress(OSError):  # no such model: driving it fails clearly
            hashes["driver"] = driver_sha256(run.driver_path)
    if scorer:
        for path in parse_scorer_spec(scorer).model_paths():
            hashes[str(path)] = sha256_file(path)
    return hashes


def _key(run: RunSpec, monitor: OnlineMonitor) -> str:
    """What a run's record depends on: spec, driver, simulator, scorer, the sha256 of every
    model behind them and, with a fail-safe
    acting, the thresholds and the fail-safe (a watching monitor's trace does not depend on
    its threshold: the baseline arm serves every threshold and mode)."""
    config = monitor.config
    payload: dict[str, Any] = {
        "episode": run.episode.to_dict(),
        "driver": run.driver,
        "driver_path": str(run.driver_path),
        "models": _model_hashes(run, config.calibration.get("scorer")),
        "simulator": SIMULATOR_VERSION,
        "label": monitor.label,
        "scorer": config.calibration.get("scorer", getattr(monitor.scorer, "name", "")),
    }
    if config.failsafe is not None:
        payload.update(
            threshold=config.threshold,
            release=config.release,
            window_s=config.window_s,
            failsafe=asdict(config.failsafe),
        )
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _measure(
    run: RunSpec,
    out: Path,
    monitor: OnlineMonitor,
    driver: Driver | None,
    cache: Any,
    threads: int,
):
    """Drive one run with ``monitor`` and return its record: the result, the monitor's report
    and its score trace with the failure onsets (lead times and false alarms follow from them
    for any threshold: :func:`_warnings`)."""
    result = simulate(
        run, out, driver=driver, monitors=[monitor], quiet=True, threads=threads, _cache=cache
    )
    episode, report, trace = result.episode, monitor.report, monitor.trace
    assert episode is not None
    last = len(trace["t_ns"]) - 1
    return {
        "failures": episode.failures,
        "laps": episode.laps,
        "frames": episode.frames,
        "failure_ns": [int(trace["t_ns"][min(frame, last)]) for frame in episode.failure_frames],
        "t_ns": trace["t_ns"].tolist(),
        "score": trace["score"].tolist(),
        "intensity": trace["intensity"].tolist(),
        **{k: v for k, v in report.to_dict().items() if k != "label"},
    }


def _alarm(record: dict[str, Any], config: Any) -> tuple[np.ndarray, np.ndarray]:
    """(frame times, alarm per frame) of a watched run against ``config``'s threshold."""
    t_ns = np.asarray(record["t_ns"], dtype=np.int64)
    return t_ns, alarm_series(t_ns, np.asarray(record["score"]), config.threshold, config.window_s)


def _never_alarms(record: dict[str, Any], config: Any) -> bool:
    """Whether the watched run never raised an alarm against ``config``'s engage threshold.
    Then the fail-safe would never engage and, runs being deterministic for their spec, the
    run with it is the baseline run itself: the study takes the baseline's record for it
    instead of driving it again (its row says ``failsafe_driven: false``; no log is written)."""
    return not _alarm(record, config)[1].any()


def _never_engages(record: dict[str, Any], config: Any) -> bool:
    """Whether the fail-safe of ``config`` would never engage on the watched run ``record``:
    the monitor never alarms, the condition never reaches the level; the random trigger always
    engages."""
    trigger = config.failsafe.trigger
    if trigger == "condition":
        return max(record["intensity"], default=0.0) < config.failsafe.condition_level
    return trigger == "monitor" and _never_alarms(record, config)


def _first_alarm_intensity(record: dict[str, Any], config: Any) -> float | None:
    """The condition intensity at the watched run's first alarm against ``config`` (None: it
    never alarms)."""
    _, alarm = _alarm(record, config)
    return float(record["intensity"][int(np.argmax(alarm))]) if alarm.any() else None


def default_condition_level(
    runs: Sequence[RunSpec], bases: Sequence[dict[str, Any]], config: Any
) -> tuple[float, int]:
    """(level, runs it came from): the median condition intensity at the monitor's first alarm
    over the anomalous baseline runs with a condition (runs in nominal weather, such as
    mutants, have no intensity to read) that alarm. The level a condition-reading trigger
    would need to engage where the monitor first did, typically.

    Raises:
        ConfigError: no such run, or a median of 0 (a level that engages on every frame).
    """
    levels = [
        level
        for run, base in zip(runs, bases, strict=True)
        if run.role == "anomalous" and run.episode.condition != "nominal"
        if (level := _first_alarm_intensity(base, config)) is not None
    ]
    if not levels or float(np.median(levels)) <= 0.0:
        raise SettingError(
            ("condition_level", "trigger"),
            "{trigger} condition: the median intensity at the monitor's first alarm over the "
            f"{len(levels)} anomalous baseline runs with a condition that alarm is "
            f"{float(np.median(levels)) if levels else 'undefined'}; give {{condition_level}}",
        )
    return float(np.median(levels)), len(levels)


def _warnings(record: dict[str, Any], config: Any) -> tuple[list[float | None], int, int]:
    """(lead time per failure, nominal windows, false alarms) of a record under ``config``'s
    threshold and window (:mod:`workbench.monitoring.failsafe_metrics`)."""
    t_ns, alarm = _alarm(record, config)
    scores = np.asarray(record["score"])
    windows, false_alarms = false_alarm_windows(t_ns, scores, config.threshold, config.window_s)
    return lead_times(t_ns, alarm, record["failure_ns"]), windows, false_alarms


def _alarm_to_failure(record: dict[str, Any], config: Any) -> dict[str, list[Any]]:
    """Per failure of a watched run, the uncapped time from the start of the alarm on at its
    onset (``alarm_to_failure_s``) and whether that alarm was on from the start."""
    t_ns, alarm = _alarm(record, config)
    pairs = alarm_to_failure(t_ns, alarm, record["failure_ns"])
    return {
        "alarm_to_failure_s": [seconds for seconds, _ in pairs],
        "alarm_on_from_start": [from_start for _, from_start in pairs],
    }


def _alarm_onsets(record: dict[str, Any], config: Any) -> int:
    """Alarm onsets of a watched run against ``config``'s threshold."""
    _, alarm = _alarm(record, config)
    return int(np.sum(alarm[1:] & ~alarm[:-1]) + (alarm[0] if alarm.size else 0))


def _seconds(record: dict[str, Any]) -> float:
    """How long the run of ``record`` drove: frames times the frame period."""
    return record["frames"] * record["frame_period_ms"] / 1000.0


def _record(
    run: RunSpec,
    folder: Path,
    monitor: OnlineMonitor,
    driver: Driver | None,
    cache: Any,
    threads: int,
) -> dict[str, Any]:
    """The run's record in ``folder``: read back when it matches, else driven and written."""
    key = _key(run, monitor)
    log, saved = campaign_log_path(folder, run.name), folder / f"{run.name}.json"
    if driver is None and saved.exists() and recorded_as(log, run) == "same":
        record = json.loads(saved.read_text())
        if record.get("key") == key and "intensity" in record:  # older records lack it
            return record
    record = {"key": key, **_measure(run, log, monitor, driver, cache, threads)}
    with atomic_output(saved, "w") as handle:
        handle.write(json.dumps(record, indent=1))
    return record


def _row(
    run: RunSpec, base: dict[str, Any], acted: dict[str, Any], monitor: OnlineMonitor
) -> dict[str, Any]:
    """One run's line: the baseline record against the record with the fail-safe."""
    config, failsafe = monitor.config, monitor.config.failsafe
    assert failsafe is not None
    calibrated_on = set(config.calibration.get("nominal_simulations", []))
    distance = acted["distance_m"]
    leads, windows, false_alarms = _warnings(base, config)
    return {
        "simulation": run.name,
        "benchmark": run.benchmark,
        "role": run.role,
        "condition": run.episode.condition,
        "driver": run.driver,
        "seed": run.episode.seed,
        "start_s": run.episode.start_s,
        "speed": run.episode.speed,
        "mode": failsafe.mode,
        "fallback": failsafe.fallback if failsafe.mode == "handover" else None,
        "failures_without": base["failures"],
        "failures_with": acted["failures"],
        "prevented": max(0, base["failures"] - acted["failures"]),
        "caused": max(0, acted["failures"] - base["failures"]),
        "interventions": acted["interventions"],
        # a watched run's own count is against the threshold it was recorded with
        "alarms": acted["alarms"] if acted is not base else _alarm_onsets(base, config),
        "intervention_s": acted["intervention_s"],
        "duration_s": _seconds(acted),
        "baseline_duration_s": _seconds(base),
        "trigger": failsafe.trigger,
        "stranded": bool(acted["stranded"]),
        "distance_m": distance,
        "autonomous_m": acted["autonomous_m"],
        "autonomy_ratio": acted["autonomous_m"] / distance if distance > 0 else None,
        "laps_without": base["laps"],
        "laps_with": acted["laps"],
        "frames_without": base["frames"],
        "frames_with": acted["frames"],
        "lead_time_s": leads,
        **_alarm_to_failure(base, config),
        "first_alarm_intensity": _first_alarm_intensity(base, config),
        "time_to_safe_s": acted["time_to_safe_s"],
        "held_out": run.role == "nominal" and run.name not in calibrated_on,
        "nominal_windows": windows if run.role == "nominal" else 0,
        "false_alarms": false_alarms if run.role == "nominal" else 0,
        "latency_ms_p50": acted["latency_ms_p50"],
        "latency_ms_p99": acted["latency_ms_p99"],
        "frame_period_ms": acted["frame_period_ms"],
        "threshold": config.threshold,
        "release_threshold": config.release,
        "monitor": monitor.label,
    }


def _setting(monitor: OnlineMonitor) -> dict[str, Any]:
    config, failsafe = monitor.config, monitor.config.failsafe
    assert failsafe is not None
    return {
        "mode": failsafe.mode,
        "fallback": failsafe.fallback if failsafe.mode == "handover" else None,
        "monitor": monitor.label,
        "calibration_method": config.calibration.get("method", "gamma"),
        "confidence": config.confidence,
        "threshold": config.threshold,
        "release_confidence": config.release_confidence,
        "release_threshold": config.release,
        "failsafe": asdict(failsafe),
        "trigger": failsafe.trigger,
        "condition_level": failsafe.condition_level,
        "handover_share_target": failsafe.handover_share,
        # the expert steers from the true lane geometry: no camera, no uncertainty
        "privileged_fallback": failsafe.mode == "handover" and failsafe.fallback == "expert",
    }


def _with_condition_level(
    failsafe: FailSafeConfig,
    runs: Sequence[RunSpec],
    bases: Sequence[dict[str, Any]],
    make_monitor: MakeMonitor,
) -> FailSafeConfig:
    """``failsafe`` with the condition trigger's level set to its default when it has none."""
    if failsafe.trigger != "condition" or failsafe.condition_level is not None:
        return failsafe
    level, _ = default_condition_level(runs, bases, make_monitor(None).config)
    return replace(failsafe, condition_level=level)


def failsafe_study(
    runs: Sequence[RunSpec],
    make_monitor: MakeMonitor,
    failsafe: FailSafeConfig,
    out_dir: str | Path,
    *,
    baseline_dir: str | Path | None = None,
    driver_for: Callable[[RunSpec], Driver] | None = None,
    threads: int = DEFAULT_THREADS,
    quiet: bool = False,
) -> FailSafeStudy:
    """Record every run with the monitor watching and with its fail-safe acting; tabulate and
    summarise what changed.

    Args:
        runs: the campaign's runs (``workbench.sim.campaign.load_campaign``).
        make_monitor: builds a fresh :class:`OnlineMonitor` for one run with the fail-safe
            given, or watching only for None (``MonitorOptions.build_with``).
        failsafe: the fail-safe under study.
        out_dir: the study folder (layout: the module docstring).
        baseline_dir: the baseline arm's folder (default ``out_dir/baseline``).
        driver_for: a driver for a run instead of the one the run names (custom drivers; their
            runs are driven afresh, without resuming).
        threads: torch CPU threads of the driver and the monitor in every run
            (:func:`workbench.threads.torch_threads`).
        quiet: no progress bars.
    """
    check_threads(threads)
    out_dir = Path(out_dir)
    base_dir = Path(baseline_dir) if baseline_dir is not None else arm_dir(out_dir, BASELINE)
    for folder in (out_dir, base_dir):  # before the first run, not when it is saved
        prepare_target(folder, folder=True)
    started, cache = time.perf_counter(), _DriverCache()

    def drive(run: RunSpec, folder: Path, monitor: OnlineMonitor) -> dict[str, Any]:
        driver = driver_for(run) if driver_for is not None else None  # a fresh one per run
        return _record(run, folder, monitor, driver, cache, threads)

    rows: list[dict[str, Any]] = []
    with progress_bar(2 * len(runs), "fail-safe study runs", quiet=quiet) as advance:
        bases = []
        for run in runs:
            bases.append(drive(run, base_dir, make_monitor(None)))
            advance(1)
        failsafe = _with_condition_level(failsafe, runs, bases, make_monitor)
        for run, base in zip(runs, bases, strict=True):
            monitor = make_monitor(failsafe)
            if _never_engages(base, monitor.config):
                acted = base  # the fail-safe never engages: the same run, frame for frame
            else:
                acted = drive(run, arm_dir(out_dir, FAILSAFE), monitor)
            rows.append({**_row(run, base, acted, monitor), "failsafe_driven": acted is not base})
            advance(1)
    monitor = make_monitor(failsafe)
    table = pl.DataFrame(rows)
    write_table(table, study_table_path(out_dir))
    return FailSafeStudy(
        runs=rows,
        summary=summarise(rows, _setting(monitor)),
        out_dir=out_dir,
        seconds=time.perf_counter() - started,
        table=table,
        baseline_dir=base_dir,
    )
