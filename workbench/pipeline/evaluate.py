"""`workbench evaluate`: derived logs -> frame tables -> both protocols -> Parquet result tables."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import polars as pl

from workbench import __version__
from workbench.errors import CalibrationError, ConfigError, SettingError
from workbench.evaluation import (
    DEFAULT_PROTOCOL,
    EvaluationConfig,
    EvaluationResult,
    evaluate_frames,
    resolve_protocols,
)
from workbench.evaluation.frames import (
    OPTIONAL,
    REQUIRED,
    SCORE_PREFIX,
    check_off_track,
    nan_scores,
    score_labels,
)
from workbench.evaluation.headlines import headline
from workbench.evaluation.protocols import EVERY_PROTOCOL, protocol_names
from workbench.evaluation.references import REFERENCE_NAMES
from workbench.evaluation.uncertainty import BootstrapConfig
from workbench.progress import progress_bar


def protocols_of(choice: str) -> tuple[str, ...]:
    """A ``--protocol`` choice: ``both`` -> every protocol (faithful first), otherwise the one
    named (an older name is accepted: ``workbench`` = ``corrected``).

    Raises:
        SettingError: not a protocol name.
    """
    try:
        return resolve_protocols(choice)
    except ConfigError:
        names = ", ".join((*protocol_names(), EVERY_PROTOCOL))
        raise SettingError(
            "protocol", f"{{protocol}} must be one of {names}, got '{choice}'"
        ) from None


@dataclass(frozen=True)
class EvaluateOptions:
    """What `evaluate` does besides the protocol configuration.

    Attributes:
        protocols: protocols to run (each result row names its protocol).
        benchmark: override the benchmark of every input.
        nominal: simulation names (or log file stems) to treat as nominal; when given, every
            other input is anomalous. Default: the role in each log's metadata.
        scorers: restrict to these scorer labels (default: every /uncertainty/<label> channel).
        drop_nan: evaluate without the frames whose score is NaN (counted in the warnings and
            in ``run.json``) instead of refusing the log.
        references: the reference methods to evaluate beside the scorers (default: all of
            :data:`~workbench.evaluation.references.REFERENCE_NAMES`; ``()``: none, as
            ``--no-references``).
        bootstrap: the cluster bootstrap of the intervals (``n = 0``: none), in ``run.json``.
    """

    protocols: tuple[str, ...] = (DEFAULT_PROTOCOL,)
    benchmark: str | None = None
    nominal: tuple[str, ...] | None = None
    scorers: tuple[str, ...] | None = None
    drop_nan: bool = False
    references: tuple[str, ...] = REFERENCE_NAMES
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)


@dataclass
class EvaluationRun:
    """What an evaluation wrote, plus the headline numbers for the CLI."""

    out_dir: Path
    tables: dict[str, pl.DataFrame]
    seconds: float
    n_simulations: int
    scorers: list[str]
    warnings: list[str] = field(default_factory=list)

    def headline(self) -> pl.DataFrame:
        """Best-confidence F3 (micro, averaged over ttf) per protocol, scorer and benchmark
        (:func:`workbench.evaluation.headlines.headline`)."""
        return headline(self.tables["summary"])


def run_protocols(
    frames: pl.DataFrame,
    base: EvaluationConfig,
    protocols: Sequence[str],
    *,
    scorers: Sequence[str] | None = None,
    references: Sequence[str] = (),
    notes: list[str] | None = None,
    bootstrap: BootstrapConfig | None = None,
) -> dict[str, pl.DataFrame]:
    """Evaluate one frame table under each protocol; tables concatenated (``protocol`` column).

    The ``frames`` table is protocol-free and kept once. ``references``: the reference methods
    to evaluate too; why one was left out is appended to ``notes`` (once). ``bootstrap``
    (default: none) draws the intervals, the same draws under every protocol.
    """
    results: list[EvaluationResult] = []
    for protocol in protocols:
        # a protocol that does not use a setting (fps: the corrected one measures it) ignores it
        config = replace(base, protocol=protocol)
        results.append(
            evaluate_frames(
                frames,
                config,
                scorers=list(scorers) if scorers else None,
                references=references,
                bootstrap=bootstrap,
            )
        )
    if notes is not None:
        notes.extend(results[0].notes)
    tables: dict[str, pl.DataFrame] = {"frames": results[0].frames}
    for name in EvaluationResult.TABLES:
        if name == "frames":
            continue
        tables[name] = pl.concat([getattr(r, name) for r in results], how="diagonal_relaxed")
    return tables


def select_frame_columns(df: pl.DataFrame) -> pl.DataFrame:
    """Identity, time, off-track, condition (when logged) and the ``score:<label>`` columns of a
    frame table."""
    keep = [*REQUIRED, *[c for c in OPTIONAL if c in df.columns]]
    return df.select(*keep, *[SCORE_PREFIX + s for s in score_labels(df.columns)])


def _read_log(
    path: str | Path, options: EvaluateOptions
) -> tuple[pl.DataFrame, dict[str, Any], list[str]]:
    """The frame table of one derived log (with the overrides of ``options``), its entry in
    ``run.json``'s ``inputs`` and the warnings about it.

    Raises:
        MissingChannelError: an anomalous log without ``/track/off_track``.
        LogFormatError: a NaN score (unless ``options.drop_nan``).
        CalibrationError: no ``/uncertainty/<scorer>`` channel.
    """
    from workbench.io import channels, read_frame_table
    from workbench.io.derived import sidecar_source

    source = sidecar_source(path)
    if source:
        raise SettingError(
            "scores_only",
            f"{path} is a scores-only sidecar of {source}: it holds the scores, not the frames "
            "and off-track flags that evaluation needs; evaluate a full derived log "
            "(`workbench score` without {scores_only})",
        )
    table = read_frame_table(path)
    info = table.simulation
    changes: dict[str, Any] = {}
    if options.benchmark:
        changes["benchmark"] = options.benchmark
    if options.nominal is not None:
        listed = info.name in options.nominal or Path(path).stem in options.nominal
        changes["role"] = "nominal" if listed else "anomalous"
    if changes:
        table.simulation = info.replace(**changes)
    warnings: list[str] = []
    if not table.has_off_track:
        role = table.simulation.role
        warnings = check_off_track(
            path, info.name, role, topic=channels.OFF_TRACK, topics=table.topics
        )
    df = select_frame_columns(table.with_identity())
    if not score_labels(df.columns):
        raise CalibrationError(
            f"{path}: no /uncertainty/<scorer> channel; score the log first (workbench score)"
        )
    df, dropped = nan_scores(path, df, drop=options.drop_nan)
    warnings += [
        f"{path}: scorer '{label}': dropped {n} frame(s) with a NaN score (--drop-nan)"
        for label, n in dropped.items()
    ]
    entry = {
        "path": str(path),
        "simulation": table.simulation.name,
        "benchmark": table.simulation.benchmark,
        "role": table.simulation.role,
        "scorers": table.score_labels,
    }
    if dropped:
        entry["dropped_nan"] = dropped
    return df, entry, warnings


def _check_inputs(inputs: list[dict[str, Any]], scorers: tuple[str, ...] | None) -> None:
    names = [i["simulation"] for i in inputs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"simulation(s) given more than once: {', '.join(dupes)}")
    if scorers:
        missing_logs = [i["path"] for i in inputs if not set(scorers) <= set(i["scorers"])]
        if missing_logs:
            raise CalibrationError(
                f"log(s) without the channel of scorer(s) {', '.join(scorers)}:"
                f" {', '.join(missing_logs)}"
            )


def _check_nominal(inputs: list[dict[str, Any]], nominal: tuple[str, ...] | None) -> None:
    """Every ``--nominal`` name must name an input (simulation or file stem): a typo would
    silently evaluate that log as anomalous."""
    known = [name for i in inputs for name in (i["simulation"], Path(i["path"]).stem)]
    unknown = [name for name in nominal or () if name not in known]
    if unknown:
        simulations = ", ".join(i["simulation"] for i in inputs)
        raise SettingError(
            "nominal",
            f"{{nominal}} {', '.join(unknown)} matches no input (simulation names or file "
            f"stems; the inputs are the simulations {simulations})",
        )


def evaluate_logs(
    logs: Sequence[str | Path],
    out_dir: str | Path,
    config: EvaluationConfig | None = None,
    options: EvaluateOptions | None = None,
    *,
    quiet: bool = True,
) -> EvaluationRun:
    """Read derived logs, evaluate them and write the result tables into ``out_dir``.

    Raises:
        ConfigError: no log, or the same simulation twice.
        CalibrationError: see :func:`workbench.evaluation.evaluate_frames`.
    """
    from workbench.io.tables import write_results
    from workbench.pipeline.report import remove_report

    config = config or EvaluationConfig()
    options = options or EvaluateOptions()
    if not logs:
        raise ConfigError("evaluate needs at least one log")
    started = time.perf_counter()
    parts, inputs, warnings = [], [], []
    with progress_bar(len(logs), "read logs", quiet=quiet) as advance:
        for path in logs:
            df, entry, notes = _read_log(path, options)
            parts.append(df)
            inputs.append(entry)
            warnings += notes
            advance(1)
    _check_inputs(inputs, options.scorers)
    _check_nominal(inputs, options.nominal)
    frames = pl.concat(parts, how="diagonal_relaxed")
    warnings += _ttf_longer_than_logs(frames, config.ttfs)
    notes: list[str] = []
    tables = run_protocols(
        frames,
        config,
        options.protocols,
        scorers=options.scorers,
        references=options.references,
        notes=notes,
        bootstrap=options.bootstrap,
    )
    warnings += notes
    seconds = time.perf_counter() - started
    run = {
        "command": "evaluate",
        "workbench_version": __version__,
        "protocols": list(options.protocols),
        "config": config.to_dict(),
        "inputs": inputs,
        "overrides": {
            "benchmark": options.benchmark,
            "nominal": sorted(set(options.nominal)) if options.nominal else None,
        },
        "references": {
            "evaluated": sorted(
                tables["summary"].filter(pl.col("kind") == "reference")["scorer"].unique().to_list()
            ),
            "left_out": notes,
        },
        "warmup_s": {"seconds": config.warmup_s, "excluded": config.exclude_warmup},
        "bootstrap": options.bootstrap.to_dict(),
        "seconds": round(seconds, 3),
    }
    write_results(out_dir, tables, run)
    remove_report(out_dir)  # it described the run before (a new one: `report`, `--report`)
    used = tables["thresholds"]["scorer"].unique().to_list()
    scorers = sorted(s for s in used if s not in REFERENCE_NAMES)
    return EvaluationRun(Path(out_dir), tables, seconds, len(inputs), scorers, warnings)


def _ttf_longer_than_logs(frames: pl.DataFrame, ttfs: Sequence[float]) -> list[str]:
    """A time to failure longer than an anomalous log: its windows before a failure are cut
    at the start of the log, so that TTF measures less than it says."""
    longest = max(ttfs)
    durations = (
        frames.filter(pl.col("role") == "anomalous")
        .group_by("simulation", maintain_order=True)
        .agg(((pl.col("t_ns").max() - pl.col("t_ns").min()) / 1e9).alias("seconds"))
        .filter(pl.col("seconds") < longest)
    )
    return [
        f"--ttf {longest:g} s is longer than simulation '{row['simulation']}' "
        f"({row['seconds']:.2f} s): its windows before a failure are cut at the start of the log"
        for row in durations.iter_rows(named=True)
    ]


def parse_calibration(items: Sequence[str]) -> dict[str, tuple[str, ...]] | None:
    """``["ood=nom1,nom2", ...]`` -> ``{"ood": ("nom1", "nom2")}``; None when empty."""
    if not items:
        return None
    mapping: dict[str, tuple[str, ...]] = {}
    for item in items:
        benchmark, sep, sims = item.partition("=")
        names = tuple(s.strip() for s in sims.split(",") if s.strip())
        if not sep or not benchmark.strip() or not names:
            raise SettingError(
                "calibrate",
                f"{{calibrate}} expects BENCHMARK=NOMINAL_SIM[,NOMINAL_SIM...], got '{item}'",
            )
        mapping[benchmark.strip()] = names
    return mapping
