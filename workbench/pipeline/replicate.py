"""`workbench replicate icst2024`: re-derive the paper's results from its published score traces.

Reads the replication-package layout (``shared/icst2024`` or a full clone of the upstream
repository), builds one long frame table per model (the score CSV's stem), evaluates each with
the requested protocols under the paper's calibration groups, and writes the result tables with a
``model`` column, plus ``conformance`` against the published ``results/<fps>_fps`` when present.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

from workbench import __version__
from workbench.errors import LogFormatError
from workbench.evaluation import EvaluationConfig
from workbench.evaluation.conformance import conformance
from workbench.pipeline.evaluate import compare_across, run_protocols
from workbench.progress import progress_bar


@dataclass(frozen=True)
class ReplicateOptions:
    """Options of the replication.

    Attributes:
        protocols: protocols to run (default both).
        fps: the fixed frame rate of the published results (35); also the rate of the rebuilt
            timestamps.
        off_track_run_s: length of each rebuilt off-track run in seconds; 0 = one frame, the
            shortest run consistent with the onsets (the published off-track series are not
            available; see docs/evaluation.md for why one frame is the default).
        models: restrict to these models (CSV stems); default every model found.
        confidences, ttfs, aggregation: as for `evaluate`.
    """

    protocols: tuple[str, ...] = ("icst2024", "workbench")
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
    files = icst2024.find_score_files(data_dir)
    onsets = icst2024.read_failures(data_dir, prefer=f"{options.fps}_fps")
    models = sorted(files["model"].unique().to_list())
    if options.models:
        unknown = [m for m in options.models if m not in models]
        if unknown:
            raise LogFormatError(
                f"{data_dir}: no score CSV of model(s) {', '.join(unknown)} (models: {', '.join(models)})"
            )
        models = list(options.models)
    base = EvaluationConfig(
        confidences=options.confidences,
        ttfs=options.ttfs,
        aggregation=options.aggregation,
        fps=options.fps,
        calibration=icst2024.CALIBRATION,
    )
    run_frames = max(1, int(round(options.off_track_run_s * options.fps)))
    collected: dict[str, list[pl.DataFrame]] = {}
    skipped: list[str] = []
    evaluated: list[str] = []
    eval_seconds = 0.0
    with progress_bar(len(models), "replicate icst2024", quiet=quiet) as advance:
        for model in models:
            mine = files.filter(pl.col("model") == model)
            present = set(mine["simulation"].to_list())
            # each benchmark needs its calibration run; drop the benchmarks a model lacks it for
            evaluable = {
                b
                for b, name in zip(mine["benchmark"], mine["simulation"], strict=True)
                if name in onsets
            }
            usable = {
                b: sims
                for b, sims in icst2024.CALIBRATION.items()
                if set(sims) <= present and b in evaluable
            }
            lacking = sorted((set(icst2024.CALIBRATION) & evaluable) - set(usable))
            if not usable:
                skipped.append(
                    f"{model}: no nominal run ({', '.join(icst2024.NOMINAL_SIMULATIONS)})"
                )
                advance(1)
                continue
            keep = mine.filter(
                pl.col("benchmark").is_in(list(usable))
                | pl.col("simulation").is_in(list(icst2024.NOMINAL_SIMULATIONS))
            )
            try:
                frames = icst2024.frame_table(
                    keep, onsets, fps=options.fps, off_track_run_frames=run_frames
                )
            except (
                LogFormatError
            ) as error:  # a full clone holds CSVs of other shapes: skip, say why
                skipped.append(f"{model}: {error}")
                advance(1)
                continue
            if frames.height == 0 or frames.filter(pl.col("role") == "anomalous").height == 0:
                skipped.append(f"{model}: no anomalous simulation with known failure onsets")
                advance(1)
                continue
            if lacking:
                skipped.append(
                    f"{model}: benchmark(s) {', '.join(lacking)} left out (no calibration run)"
                )
            config = EvaluationConfig(
                **{**base.to_dict(), "calibration": usable, "protocol": "workbench"}
            )
            t0 = time.perf_counter()
            tables = run_protocols(frames, config, options.protocols)
            eval_seconds += time.perf_counter() - t0
            for name, df in tables.items():
                collected.setdefault(name, []).append(
                    df.select(pl.lit(model).alias("model"), pl.all())
                )
            evaluated.append(model)
            advance(1)
    if not evaluated:
        raise LogFormatError(f"{data_dir}: no model could be evaluated ({'; '.join(skipped)})")
    tables = {name: pl.concat(parts, how="diagonal_relaxed") for name, parts in collected.items()}
    t0 = time.perf_counter()
    tables["comparisons"] = compare_across(tables["summary"], key="model")
    eval_seconds += time.perf_counter() - t0
    published = icst2024.read_published_results(data_dir, f"{options.fps}_fps")
    if published.height and "icst2024" in options.protocols:
        faithful = tables["failures"].filter(pl.col("protocol") == "icst2024")
        th = tables["thresholds"].filter(pl.col("protocol") == "icst2024")
        tables["conformance"] = conformance(
            faithful, th, published.filter(pl.col("model").is_in(evaluated))
        )
    seconds = time.perf_counter() - started
    run = {
        "command": "replicate icst2024",
        "workbench_version": __version__,
        "data_dir": str(Path(data_dir).resolve()),
        "protocols": list(options.protocols),
        "config": {**base.to_dict(), "protocol": list(options.protocols)},
        "off_track_run_frames": run_frames,
        "models": evaluated,
        "skipped": skipped,
        "n_simulations": int(tables["simulations"]["simulation"].n_unique()),
        "seconds": round(seconds, 3),
        "evaluate_seconds": round(eval_seconds, 3),
    }
    write_results(out_dir, tables, run)
    return ReplicationRun(Path(out_dir), tables, seconds, eval_seconds, evaluated, skipped)


def protocol_deltas(summary: pl.DataFrame) -> pl.DataFrame:
    """Per model and benchmark: recall and F3 (macro: mean over simulations, averaged over ttf)
    under each protocol and the change corrected - faithful, at every confidence level."""
    macro = summary.filter(
        (pl.col("level") == "benchmark")
        & (pl.col("averaging") == "macro")
        & pl.col("ttf").is_null()
    )
    wide = macro.select("model", "benchmark", "confidence", "protocol", "recall", "f3").pivot(
        on="protocol", index=["model", "benchmark", "confidence"], values=["recall", "f3"]
    )
    needed = {"recall_icst2024", "recall_workbench", "f3_icst2024", "f3_workbench"}
    if not needed <= set(wide.columns):
        return pl.DataFrame()
    return wide.with_columns(
        (pl.col("recall_workbench") - pl.col("recall_icst2024")).alias("delta_recall"),
        (pl.col("f3_workbench") - pl.col("f3_icst2024")).alias("delta_f3"),
    ).sort("model", "benchmark", "confidence")


def sequence_or_none(values: Sequence[str] | None) -> tuple[str, ...] | None:
    return tuple(values) if values else None
