"""The end-to-end demo: the README's main command, on the shipped ``sample_logs/``.

1. train the SelfOracle VAE on the nominal sample log (short and seeded: its 157 MB checkpoint
   cannot ship in the repository, so the demo makes it);
2. score every sample log with DE5, MC-Dropout, SelfOracle and ThirdEye (derived MCAP logs);
3. evaluate them with the corrected protocol (Parquet tables);
4. write the HTML + Markdown report;
5. write a rerun recording of one anomalous log.

Each step resumes: a rerun reuses what the previous one wrote (``force`` recomputes).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

from workbench.errors import ConfigError, SettingError
from workbench.io.mcap_log import LogReader
from workbench.resources import sample_logs_dir

DEMO_SCORERS = (
    "deep_ensemble",
    "mc_dropout:samples=32",
    "selforacle:model={selforacle}",
    "thirdeye",
)


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs on and where it writes.

    Attributes:
        out_dir: everything goes here (``models/``, ``scored/``, ``results/``, ``*.rrd``).
        logs: the simulation logs (default: every ``sample_logs/*.mcap``).
        scorers: scorer specs; ``{selforacle}`` is replaced by the checkpoint the demo trains.
        selforacle_epochs: training epochs of the VAE (short: a demo, not a study).
        confidence: confidence level of the summary printed at the end.
        force: recompute every step.
        executor: where the scorers run: ``processes`` (one one-thread worker per CPU; on 2
            cores 66.5 s against 91.9 s for one process with two threads) or ``local``.
    """

    out_dir: Path = Path("demo_out")
    logs: tuple[Path, ...] = ()
    scorers: tuple[str, ...] = DEMO_SCORERS
    selforacle_epochs: int = 8
    confidence: float = 0.999
    force: bool = False
    executor: str = "processes"

    def __post_init__(self) -> None:
        if self.selforacle_epochs < 1:
            raise SettingError(
                "selforacle_epochs",
                f"{{selforacle_epochs}} must be >= 1, got {self.selforacle_epochs}",
            )


@dataclass
class DemoResult:
    """Where the demo's outputs are and how long each step took."""

    out_dir: Path
    scored: list[Path]
    results: Path
    report: Path
    recording: Path
    summary: pl.DataFrame
    seconds: dict[str, float] = field(default_factory=dict)


def sample_logs(folder: Path | None = None) -> tuple[Path, ...]:
    """The shipped sample logs (``sample_logs/*.mcap``; package data when installed)."""
    folder = folder or sample_logs_dir()
    logs = tuple(sorted(folder.glob("*.mcap")))
    if not logs:
        raise ConfigError(
            f"{folder}: no .mcap sample logs; regenerate them with scripts/make_sample_logs.sh"
        )
    return logs


def _roles(logs: Sequence[Path]) -> dict[Path, str]:
    roles = {}
    for path in logs:
        with LogReader(path) as reader:
            roles[path] = reader.simulation().role
    return roles


def headline(summary: pl.DataFrame, confidence: float) -> pl.DataFrame:
    """Per scorer, pooled over every anomalous simulation (micro), at ``confidence``: precision,
    recall and F3 at each TTF and averaged over TTF."""
    rows = summary.filter(
        (pl.col("level") == "all")
        & (pl.col("averaging") == "micro")
        & ((pl.col("confidence") - confidence).abs() < 1e-12)
    )
    if rows.is_empty():  # a single benchmark: its own pooled row is the same thing
        rows = summary.filter(
            (pl.col("level") == "benchmark")
            & (pl.col("averaging") == "micro")
            & ((pl.col("confidence") - confidence).abs() < 1e-12)
        )
    return rows.select("scorer", "ttf", "failures", "tp", "fp", "precision", "recall", "f3").sort(
        "scorer", "ttf", nulls_last=True
    )


def run_demo(config: DemoConfig | None = None, *, quiet: bool = False) -> DemoResult:
    """Run the whole demo; see the module docstring."""
    from workbench.evaluation.config import EvaluationConfig
    from workbench.io.tables import read_table
    from workbench.pipeline.evaluate import evaluate_logs
    from workbench.pipeline.report import write_report
    from workbench.pipeline.score import ScoreOptions, score_logs
    from workbench.pipeline.train_selforacle import train_selforacle_from_logs
    from workbench.pipeline.view import ViewRequest, view
    from workbench.scoring.registry import parse_scorer_spec
    from workbench.viz.timeline import ViewConfig

    config = config or DemoConfig()
    out = Path(config.out_dir)
    logs = config.logs or sample_logs()
    roles = _roles(logs)
    nominal = [p for p in logs if roles[p] == "nominal"]
    anomalous = [p for p in logs if roles[p] == "anomalous"]
    if not nominal or not anomalous:
        raise ConfigError("the demo needs at least one nominal and one anomalous log")
    seconds: dict[str, float] = {}

    started = time.perf_counter()
    selforacle = out / "models" / "selforacle.safetensors"
    if config.force or not selforacle.exists():
        train_selforacle_from_logs(
            nominal, selforacle, epochs=config.selforacle_epochs, seed=0, threads=2, quiet=quiet
        )
    seconds["train selforacle"] = time.perf_counter() - started

    started = time.perf_counter()
    specs = [parse_scorer_spec(s.format(selforacle=selforacle)) for s in config.scorers]
    scored = [
        r.output
        for r in score_logs(
            logs,
            specs,
            ScoreOptions(out_dir=out / "scored", force=config.force, executor=config.executor),
            quiet=quiet,
        )
    ]
    seconds["score"] = time.perf_counter() - started

    started = time.perf_counter()
    results = out / "results"
    evaluate_logs(scored, results, EvaluationConfig(), quiet=quiet)  # the corrected protocol
    seconds["evaluate"] = time.perf_counter() - started

    started = time.perf_counter()
    report = write_report(results, quiet=quiet).html
    seconds["report"] = time.perf_counter() - started

    started = time.perf_counter()
    shown = next(s for s, source in zip(scored, logs, strict=True) if roles[source] == "anomalous")
    recording = out / f"{shown.stem}.rrd"
    view(
        ViewRequest(
            logs=(shown,),
            mode="save",
            out=recording,
            results=results,
            config=ViewConfig(confidence=config.confidence),
        ),
        quiet=quiet,
    )
    seconds["view"] = time.perf_counter() - started

    summary = headline(read_table(results, "summary"), config.confidence)
    return DemoResult(
        out_dir=out,
        scored=scored,
        results=results,
        report=report,
        recording=recording,
        summary=summary,
        seconds=seconds,
    )
