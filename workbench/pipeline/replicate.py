"""`workbench replicate icst2024`: re-derive the paper's results from its published score traces.

Reads the replication-package layout (``shared/icst2024`` or a full clone of the upstream
repository), builds one long frame table per model (the score CSV's stem), evaluates each with
the requested protocols under the paper's calibration groups, and writes the result tables with a
``model`` column, plus ``conformance`` against the published ``results/<fps>_fps`` when present.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import polars as pl

from workbench import __version__
from workbench.errors import LogFormatError
from workbench.evaluation import EvaluationConfig, get_protocol, protocol_names
from workbench.evaluation.conformance import conformance
from workbench.pipeline.evaluate import compare_across, run_protocols
from workbench.progress import progress_bar


@dataclass(frozen=True)
class ReplicateOptions:
    """Options of the replication.

    Attributes:
        protocols: protocols to run (default every one, faithful first).
        fps: the fixed frame rate of the published results (35); also the rate of the rebuilt
            timestamps.
        off_track_run_s: length of each rebuilt off-track run in seconds; 0 = one frame, the
            shortest run consistent with the onsets (the published off-track series are not
            available; see docs/evaluation.md for why one frame is the default).
        models: restrict to these models (CSV stems); default every model found.
        confidences, ttfs, aggregation: as for `evaluate`.
    """

    protocols: tuple[str, ...] = protocol_names()
    fps: int = 35
    off_track_run_s: float = 0.0
    models: tuple[str, ...] | None = None
    confidences: tuple[float, ...] = EvaluationConfig().confidences
    ttfs: tuple[float, ...] = EvaluationConfig().ttfs
    aggregation: str = "max"


@dataclass
class ReplicationRun:
    out_dir: Path
    tables: dict[str, pl.DataFrame]
    seconds: float
    evaluate_seconds: float
    models: list[str]
    skipped: list[str] = field(default_factory=list)


def _evaluate_models(
    data_dir: str | Path, options: ReplicateOptions, base: EvaluationConfig, quiet: bool
) -> tuple[dict[str, pl.DataFrame], list[str], list[str], float]:
    """Every evaluable model under each protocol: (tables with a ``model`` column, models
    evaluated, notes on models or benchmarks skipped, seconds spent evaluating)."""
    from workbench.io import icst2024

    files = icst2024.find_score_files(data_dir)
    onsets = icst2024.read_failures(data_dir, prefer=f"{options.fps}_fps")
    models = sorted(files["model"].unique().to_list())
    if options.models:
        unknown = [m for m in options.models if m not in models]
        if unknown:
            raise LogFormatError(
                f"{data_dir}: no score CSV of model(s) {', '.join(unknown)}"
                f" (models: {', '.join(models)})"
            )
        models = list(options.models)
    run_frames = off_track_run_frames(options)
    collected: dict[str, list[pl.DataFrame]] = {}
    skipped: list[str] = []
    evaluated: list[str] = []
    seconds = 0.0
    with progress_bar(len(models), "replicate icst2024", quiet=quiet) as advance:
        for model in models:
            prepared = icst2024.model_frames(
                files, onsets, model, fps=options.fps, off_track_run_frames=run_frames
            )
            skipped.extend(prepared.notes)
            if prepared.frames is not None:
                t0 = time.perf_counter()
                config = replace(base, calibration=prepared.calibration)
                tables = run_protocols(prepared.frames, config, options.protocols)
                seconds += time.perf_counter() - t0
                for name, df in tables.items():
                    collected.setdefault(name, []).append(
                        df.select(pl.lit(model).alias("model"), pl.all())
                    )
                evaluated.append(model)
            advance(1)
    if not evaluated:
        raise LogFormatError(f"{data_dir}: no model could be evaluated ({'; '.join(skipped)})")
    tables = {name: pl.concat(parts, how="diagonal_relaxed") for name, parts in collected.items()}
    return tables, evaluated, skipped, seconds


def off_track_run_frames(options: ReplicateOptions) -> int:
    """Frames of each rebuilt off-track run (at least one)."""
    return max(1, int(round(options.off_track_run_s * options.fps)))


def replicate_icst2024(
    data_dir: str | Path,
    out_dir: str | Path,
    options: ReplicateOptions | None = None,
    *,
    quiet: bool = True,
) -> ReplicationRun:
    """Evaluate every model of a replication-package folder and write the tables to ``out_dir``.

    Raises:
        LogFormatError: not a replication-package layout, no failure onsets, no model with the
            nominal runs of the calibration.
    """
    from workbench.io import icst2024
    from workbench.io.tables import write_results

    options = options or ReplicateOptions()
    started = time.perf_counter()
    base = EvaluationConfig(
        confidences=options.confidences,
        ttfs=options.ttfs,
        aggregation=options.aggregation,
        fps=options.fps,
        calibration=icst2024.CALIBRATION,
    )
    tables, evaluated, skipped, eval_seconds = _evaluate_models(data_dir, options, base, quiet)
    t0 = time.perf_counter()
    tables["comparisons"] = compare_across(tables["summary"], key="model")
    eval_seconds += time.perf_counter() - t0
    published = icst2024.read_published_results(data_dir, f"{options.fps}_fps")
    faithful = [p for p in options.protocols if get_protocol(p).reproduces_published]
    if published.height and faithful:
        mine = pl.col("protocol") == faithful[0]
        tables["conformance"] = conformance(
            tables["failures"].filter(mine),
            tables["thresholds"].filter(mine),
            published.filter(pl.col("model").is_in(evaluated)),
        )
    seconds = time.perf_counter() - started
    run = {
        "command": "replicate icst2024",
        "workbench_version": __version__,
        "data_dir": str(Path(data_dir).resolve()),
        "protocols": list(options.protocols),
        "config": {**base.to_dict(), "protocol": list(options.protocols)},
        "off_track_run_frames": off_track_run_frames(options),
        "models": evaluated,
        "skipped": skipped,
        "n_simulations": int(tables["simulations"]["simulation"].n_unique()),
        "seconds": round(seconds, 3),
        "evaluate_seconds": round(eval_seconds, 3),
    }
    write_results(out_dir, tables, run)
    return ReplicationRun(Path(out_dir), tables, seconds, eval_seconds, evaluated, skipped)
