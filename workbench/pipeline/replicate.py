"""`workbench replicate icst2024`: re-derive the paper's results from its published score traces.

Reads the replication-package layout (``shared/icst2024`` or a full clone of the upstream
repository), builds one long frame table per model (the score CSV's stem), evaluates each with
the requested protocols under the paper's calibration groups, and writes the result tables with a
``model`` column, plus ``conformance`` against the published ``results/<fps>_fps`` when present.
The reference ``always_anomalous`` is evaluated beside the models as one more ``model``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import polars as pl

from workbench import __version__
from workbench.errors import LogFormatError, SettingError, link_loop, no_such
from workbench.evaluation import EvaluationConfig, get_protocol, offtrack, protocol_names
from workbench.evaluation.conformance import conformance
from workbench.evaluation.evaluate import comparison_kind
from workbench.evaluation.frames import SCORE_PREFIX
from workbench.evaluation.references import ALWAYS_ANOMALOUS
from workbench.evaluation.stats import compare_methods
from workbench.pipeline.evaluate import run_protocols
from workbench.progress import progress_bar

BENCH_TABLE = "bench_scorers"  # written by `workbench bench scorers`


@dataclass(frozen=True)
class ReplicateOptions:
    """Options of the replication.

    Attributes:
        protocols: protocols to run (default every one, faithful first).
        fps: the fixed frame rate of the published results (35); also the rate of the rebuilt
            timestamps.
        off_track: how the unpublished off-track runs are rebuilt
            (``workbench.evaluation.offtrack``): ``published`` (default: reproduce the
            published undetectable sets of each simulation that has them, else a length fitted
            to the other simulations of its benchmark), ``fitted`` (that leave-one-out length
            for every simulation) or a length in seconds for every run (0 = one frame).
        published: folder of the published results (``t<conf>/<model>.csv``, or a package
            folder holding ``results/<fps>_fps``); default ``DATA_DIR/results/<fps>_fps``.
        models: restrict to these models (CSV stems); default every model found.
        bench: ``bench_scorers.parquet`` (or a folder holding it) whose figures are put beside
            the package's timing files in the ``package_costs`` table.
        confidences, ttfs, aggregation: as for `evaluate`.
    """

    protocols: tuple[str, ...] = protocol_names()
    fps: int = 35
    off_track: str = "published"
    published: Path | None = None
    models: tuple[str, ...] | None = None
    bench: Path | None = None
    confidences: tuple[float, ...] = EvaluationConfig().confidences
    ttfs: tuple[float, ...] = EvaluationConfig().ttfs
    aggregation: str = "max"

    def off_track_mode(self) -> tuple[str, int]:
        """(mode of ``workbench.evaluation.offtrack.rebuild_runs``, frames of a fixed run).

        Raises:
            SettingError: neither a mode nor a number of seconds >= 0.
        """
        if self.off_track in ("published", "fitted"):
            return self.off_track, 1
        try:
            seconds = float(self.off_track)
        except ValueError:
            seconds = -1.0
        if not seconds >= 0:
            raise SettingError(
                "off_track",
                "{off_track} must be published, fitted or a run length in seconds >= 0,"
                f" got '{self.off_track}'",
            )
        return "fixed", max(1, int(round(seconds * self.fps)))


@dataclass
class ReplicationRun:
    out_dir: Path
    tables: dict[str, pl.DataFrame]
    seconds: float
    evaluate_seconds: float
    models: list[str]
    skipped: list[str] = field(default_factory=list)
    off_track: offtrack.RebuiltRuns | None = None


def _models_to_evaluate(
    files: pl.DataFrame, options: ReplicateOptions, data_dir: Path
) -> list[str]:
    models = sorted(files["model"].unique().to_list())
    if not options.models:
        return models
    unknown = [m for m in options.models if m not in models]
    if unknown:
        raise LogFormatError(
            f"{data_dir}: no score CSV of model(s) {', '.join(unknown)}"
            f" (models: {', '.join(models)})"
        )
    return list(options.models)


def rebuilt_off_track(
    onsets: dict[str, list[int]], published: pl.DataFrame, options: ReplicateOptions
) -> offtrack.RebuiltRuns:
    """The off-track runs of every simulation with onsets (``options.off_track``), from the
    published undetectable sets of every published table (any model, any confidence)."""
    mode, frames = options.off_track_mode()
    return offtrack.rebuild_runs(
        onsets,
        {name: name.split("/")[0] for name in onsets},
        offtrack.published_undetectable(published),
        fps=options.fps,
        mode=mode,
        fixed_frames=frames,
    )


def _evaluate_models(
    data_dir: Path,
    files: pl.DataFrame,
    options: ReplicateOptions,
    base: EvaluationConfig,
    onsets: dict[str, list[int]],
    runs: offtrack.RebuiltRuns,
    quiet: bool,
) -> tuple[dict[str, pl.DataFrame], list[str], list[str], float]:
    """Every evaluable model under each protocol: (tables with a ``model`` column, models
    evaluated, notes on models or benchmarks skipped, seconds spent evaluating)."""
    from workbench.io import icst2024

    models = _models_to_evaluate(files, options, data_dir)

    def off_track(name: str, n_frames: int) -> np.ndarray:
        return offtrack.off_track_series(n_frames, onsets[name], runs.runs[name])

    collected: dict[str, list[pl.DataFrame]] = {}
    skipped: list[str] = []
    evaluated: list[str] = []
    seconds = 0.0
    widest: tuple[pl.DataFrame, EvaluationConfig] | None = None
    with progress_bar(len(models), "replicate icst2024", quiet=quiet) as advance:
        for model in models:
            prepared = icst2024.model_frames(
                files,
                onsets,
                model,
                fps=options.fps,
                off_track=off_track,
                calibration=base.calibration,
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
                if widest is None or prepared.frames.height > widest[0].height:
                    widest = (prepared.frames, config)
            advance(1)
    if not evaluated or widest is None:
        raise LogFormatError(f"{data_dir}: no model could be evaluated ({'; '.join(skipped)})")
    t0 = time.perf_counter()
    for name, df in _always_anomalous(*widest, options.protocols).items():
        collected[name].append(df)
    seconds += time.perf_counter() - t0
    tables = {name: pl.concat(parts, how="diagonal_relaxed") for name, parts in collected.items()}
    return tables, evaluated, skipped, seconds


def _check_folders(data_dir: Path, out_dir: Path) -> None:
    """The package must be a folder, and the results must go outside it (inputs are never
    modified: ``--out`` inside it would mix our tables into the published ones)."""
    if not data_dir.is_dir():
        if link_loop(data_dir) is not None:
            raise LogFormatError(no_such(data_dir, "replication-package folder"))
        what = "is a file" if data_dir.exists() else "no such folder"
        raise LogFormatError(f"{data_dir}: {what}; expected a replication-package folder")
    if out_dir.resolve().is_relative_to(data_dir.resolve()):
        raise SettingError(
            "out_dir",
            f"{{out_dir}} {out_dir}: inside the replication package {data_dir}, an input that is "
            "never modified; choose a folder outside it",
        )


def _always_anomalous(
    frames: pl.DataFrame, config: EvaluationConfig, protocols: Sequence[str]
) -> dict[str, pl.DataFrame]:
    """The reference ``always_anomalous`` as one more model, on the frames of the model that
    covers the most simulations (the traces have no other reference channel): its outcome
    depends on the runs' roles and failures only, alike for every model."""
    runs = frames.select([c for c in frames.columns if not c.startswith(SCORE_PREFIX)])
    tables = run_protocols(runs, config, protocols, references=(ALWAYS_ANOMALOUS,))
    return {
        n: df.select(pl.lit(ALWAYS_ANOMALOUS).alias("model"), pl.all()) for n, df in tables.items()
    }


def package_costs_beside(costs: pl.DataFrame, bench: pl.DataFrame | None) -> pl.DataFrame:
    """The package's timing runs (``workbench.io.package_costs``) with the ``bench scorers``
    figures of the same scorer and size beside them: ``case`` (``de5``, ``mcd_s32``, ...),
    ``bench_ms_batch<B>`` (median ms per frame at each batch size) and ``bench_peak_rss_mb``;
    null where the benchmark has no such case."""
    size = pl.col("size").cast(pl.String)
    case = (
        pl.when(pl.col("method") == "deep_ensemble")
        .then(pl.lit("de") + size)
        .when(pl.col("method") == "mc_dropout")
        .then(pl.lit("mcd_s") + size)
        .otherwise(pl.col("method"))
    )
    costs = costs.with_columns(case.alias("case"))
    if bench is None or bench.height == 0:
        return costs
    per_batch = [
        bench.filter(pl.col("batch") == batch).select(
            "case", pl.col("ms_per_frame").alias(f"bench_ms_batch{batch}")
        )
        for batch in sorted(bench["batch"].unique().to_list())
    ]
    peak = bench.group_by("case").agg(pl.col("peak_rss_mb").max().alias("bench_peak_rss_mb"))
    for part in [*per_batch, peak]:
        costs = costs.join(part, on="case", how="left")
    return costs


def _package_costs(data_dir: Path, bench: Path | None) -> pl.DataFrame:
    """``package_costs`` of the package folder (empty without its timing files)."""
    from workbench.io.package_costs import read_package_costs
    from workbench.io.tables import has_table, read_table

    costs = read_package_costs(data_dir)
    if bench is None or costs.height == 0:
        return package_costs_beside(costs, None)
    folder, name = (bench, BENCH_TABLE) if bench.is_dir() else (bench.parent, bench.stem)
    if not has_table(folder, name):
        raise SettingError(
            "bench", f"{{bench}} {bench}: no {BENCH_TABLE}.parquet (workbench bench scorers)"
        )
    return package_costs_beside(costs, read_table(folder, name))


def _qualified(
    files: pl.DataFrame, onsets: dict[str, list[int]], published: pl.DataFrame
) -> tuple[dict[str, list[int]], pl.DataFrame]:
    """Onsets and published rows under the simulation names of the score files (the package's
    15 fps tables write bare names: ``workbench.io.icst2024.qualified_names``)."""
    from workbench.io import icst2024

    known = files["simulation"].unique().to_list()
    names = icst2024.qualified_names([*onsets, *published["simulation"].to_list()], known)
    if not names:
        return onsets, published
    qualified = {names.get(n, n): v for n, v in onsets.items()}
    return qualified, published.with_columns(pl.col("simulation").replace(names))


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
    from workbench.io import icst2024, icst2024_published
    from workbench.io.tables import write_results

    options = options or ReplicateOptions()
    started = time.perf_counter()
    data_dir = Path(data_dir)
    _check_folders(data_dir, Path(out_dir))
    base = EvaluationConfig(
        confidences=options.confidences,
        ttfs=options.ttfs,
        aggregation=options.aggregation,
        fps=options.fps,
        calibration=icst2024.calibration_for(options.fps),
    )
    folder = icst2024_published.published_folder(options.published or data_dir, options.fps)
    published = icst2024_published.read_published_results(folder)
    if options.published is not None and published.height == 0:
        raise SettingError(
            "published",
            f"{{published}} {options.published}: no published table (t<conf>/<model>.csv, or"
            f" results/{options.fps}_fps/t<conf>/<model>.csv) in it",
        )
    files = icst2024.find_score_files(data_dir)
    onsets, published = _qualified(
        files, icst2024.read_failures(data_dir, prefer=f"{options.fps}_fps"), published
    )
    runs = rebuilt_off_track(onsets, published, options)
    tables, evaluated, skipped, eval_seconds = _evaluate_models(
        data_dir, files, options, base, onsets, runs, quiet
    )
    t0 = time.perf_counter()
    tables["comparisons"] = comparison_kind(compare_methods(tables["summary"], key="model"))
    eval_seconds += time.perf_counter() - t0
    faithful = [p for p in options.protocols if get_protocol(p).reproduces_published]
    # the published rows of what was evaluated: a level left out is no disagreement
    mine = published.filter(
        pl.col("model").is_in(evaluated)
        & pl.col("confidence").is_in(list(options.confidences))
        & pl.col("ttf").is_in(list(options.ttfs))
    )
    if mine.height and faithful:
        ours = (pl.col("protocol") == faithful[0]) & (pl.col("model") != ALWAYS_ANOMALOUS)
        tables["conformance"] = conformance(
            tables["failures"].filter(ours), tables["thresholds"].filter(ours), mine
        )
    seconds = time.perf_counter() - started
    run = {
        "command": "replicate icst2024",
        "workbench_version": __version__,
        "data_dir": str(data_dir.resolve()),
        "published": str(folder.resolve()) if published.height else None,
        "protocols": list(options.protocols),
        "config": {**base.to_dict(), "protocol": list(options.protocols)},
        "off_track": runs.to_dict(options.off_track_mode()[0], options.fps),
        "models": evaluated,
        "references": [ALWAYS_ANOMALOUS],
        "skipped": skipped,
        "n_simulations": int(tables["simulations"]["simulation"].n_unique()),
        "seconds": round(seconds, 3),
        "evaluate_seconds": round(eval_seconds, 3),
    }
    costs = _package_costs(data_dir, options.bench)
    if costs.height:
        tables["package_costs"] = costs
    write_results(out_dir, tables, run)
    return ReplicationRun(Path(out_dir), tables, seconds, eval_seconds, evaluated, skipped, runs)
