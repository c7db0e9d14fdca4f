"""`workbench evaluate`, `workbench replicate icst2024` and `workbench report`."""

from __future__ import annotations

from pathlib import Path

import typer

from workbench import defaults

from ._common import QUIET_OPTION, console, guarded, parse_float_list

# The names of workbench.evaluation.protocols (not imported here: the CLI starts without polars;
# a test checks that this text names every registered protocol).
DEFAULT_PROTOCOL = defaults.DEFAULT_PROTOCOL
PROTOCOL_HELP = (
    "corrected (default), icst2024 (faithful to the paper's package) or both;"
    " 'workbench' is still accepted for corrected."
)
CONFIDENCE_HELP = "Comma-separated Gamma confidence levels."
TTF_HELP = "Comma-separated times to failure, seconds."
CONFIDENCE_OPTION = typer.Option(
    defaults.csv(defaults.DEFAULT_CONFIDENCES), "--confidence", help=CONFIDENCE_HELP
)
TTF_OPTION = typer.Option(defaults.csv(defaults.DEFAULT_TTFS), "--ttf", help=TTF_HELP)
AGGREGATION_OPTION = typer.Option(
    defaults.DEFAULT_AGGREGATION, "--aggregation", help="Window aggregate: max or mean."
)
BOOTSTRAP_OPTION = typer.Option(
    defaults.BOOTSTRAP_REPLICATES,
    "--bootstrap",
    help="Cluster-bootstrap replicates of the 95 % intervals (0: none).",
)
SEED_OPTION = typer.Option(defaults.BOOTSTRAP_SEED, "--seed", help="Seed of the bootstrap draws.")
CLUSTER_BY_OPTION = typer.Option(
    defaults.BOOTSTRAP_CLUSTER_BY,
    "--cluster-by",
    help="Bootstrap unit: family (runs sharing a condition name) or simulation.",
)

DROP_NAN_OPTION = typer.Option(
    False,
    "--drop-nan",
    help="Evaluate without frames whose score is NaN (counted) instead of refusing the log.",
)
NO_REFERENCES_OPTION = typer.Option(
    False,
    "--no-references",
    help="Leave out the reference methods (always_anomalous, condition_intensity,"
    " drift_cte) evaluated beside the scorers by default.",
)
WARMUP_OPTION = typer.Option(
    defaults.WARMUP_S,
    "--warmup-s",
    help="Seconds at the start of each run reported apart (the simulator's start"
    " transient): first alarms are taken after them, their alarms counted apart.",
)
EXCLUDE_WARMUP_OPTION = typer.Option(
    False,
    "--exclude-warmup",
    help="Also leave the warm-up out of detection and false-alarm counts.",
)


def _print_table(table, title: str) -> None:
    import polars as pl

    console.print(title)
    # Confidence levels as written (0.99999, not 1.000 at the table's float precision).
    if "confidence" in table.columns:
        table = table.with_columns(pl.col("confidence").cast(pl.String))
    with pl.Config(
        tbl_rows=60,
        tbl_cols=12,
        fmt_str_lengths=40,
        tbl_hide_dataframe_shape=True,
        float_precision=3,
    ):
        console.print(str(table))


@guarded
def evaluate(
    logs: list[Path] = typer.Argument(
        ..., help="Derived logs (.mcap) with /uncertainty/<scorer> channels."
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Results folder (Parquet tables + run.json)."
    ),
    protocol: str = typer.Option(DEFAULT_PROTOCOL, "--protocol", help=PROTOCOL_HELP),
    confidence: str = CONFIDENCE_OPTION,
    ttf: str = TTF_OPTION,
    aggregation: str = AGGREGATION_OPTION,
    fps: float | None = typer.Option(
        None, "--fps", help="icst2024 only: fixed frame rate (default: max(frame) // max(time))."
    ),
    benchmark: str | None = typer.Option(
        None, "--benchmark", help="Override the benchmark of every log."
    ),
    nominal: list[str] = typer.Option(
        [],
        "--nominal",
        help="Simulation name or log stem to treat as nominal (repeatable); the others become "
        "anomalous.",
    ),
    calibrate: list[str] = typer.Option(
        [],
        "--calibrate",
        help="BENCHMARK=NOMINAL_SIM[,...]: calibrate a benchmark on these nominal simulations "
        "(repeatable).",
    ),
    scorer: list[str] = typer.Option(
        [], "--scorer", "-s", help="Evaluate only these scorer labels (repeatable)."
    ),
    report: bool = typer.Option(
        False, "--report", help="Also write the HTML/Markdown report into OUT."
    ),
    drop_nan: bool = DROP_NAN_OPTION,
    no_references: bool = NO_REFERENCES_OPTION,
    warmup_s: float = WARMUP_OPTION,
    exclude_warmup: bool = EXCLUDE_WARMUP_OPTION,
    bootstrap: int = BOOTSTRAP_OPTION,
    seed: int = SEED_OPTION,
    cluster_by: str = CLUSTER_BY_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Windows, Gamma thresholds, TTF detection, F3 and AUC for every scorer of the logs, and
    for the reference methods beside them."""
    from workbench.evaluation import EvaluationConfig
    from workbench.evaluation.references import REFERENCE_NAMES
    from workbench.pipeline.evaluate import (
        EvaluateOptions,
        evaluate_logs,
        parse_calibration,
        protocols_of,
    )

    config = EvaluationConfig(
        confidences=tuple(parse_float_list(confidence, "--confidence")),
        ttfs=tuple(parse_float_list(ttf, "--ttf")),
        aggregation=aggregation,
        fps=fps,
        calibration=parse_calibration(calibrate),
        warmup_s=warmup_s,
        exclude_warmup=exclude_warmup,
    )
    options = EvaluateOptions(
        protocols=protocols_of(protocol),
        benchmark=benchmark,
        nominal=tuple(nominal) if nominal else None,
        scorers=tuple(scorer) if scorer else None,
        drop_nan=drop_nan,
        references=() if no_references else REFERENCE_NAMES,
        bootstrap=_bootstrap(bootstrap, seed, cluster_by),
    )
    _print_run(evaluate_logs(logs, out, config, options, quiet=quiet))
    if report:
        _report_into(out)


def _print_run(run) -> None:
    """The warnings, sizes and headline of an evaluation."""
    for warning in run.warnings:
        console.print(f"warning: {warning}")
    console.print(
        f"{run.out_dir}: {run.n_simulations} simulations, scorers {', '.join(run.scorers)}, "
        f"{run.seconds:.2f} s"
    )
    _print_table(run.headline(), "best confidence per scorer and benchmark (micro, mean over TTF):")


def _report_into(out: Path) -> None:
    from workbench.pipeline.report import write_report

    result = write_report(out)
    console.print(f"report: {result.html}")


def _bootstrap(n: int, seed: int, cluster_by: str):
    """The bootstrap options, a bad one a usage error (exit 2)."""
    from workbench.errors import ConfigError, UsageError
    from workbench.evaluation.uncertainty import BootstrapConfig

    try:
        return BootstrapConfig(n=n, seed=seed, cluster_by=cluster_by)
    except ConfigError as error:
        raise UsageError(f"--bootstrap/--cluster-by: {error}") from None


def _print_conformance(table, fps: int) -> None:
    """Per model (every confidence level): exact rows, worst recall difference, thresholds."""
    import polars as pl

    per_model = table.filter(pl.col("confidence").is_null()).select(
        "model",
        pl.format("{}/{}", "n_exact", "n_rows").alias("exact rows"),
        (pl.col("exact_share") * 100).round(1).alias("exact %"),
        (pl.col("max_recall_difference") * 100).round(1).alias("worst ΔRe (points)"),
        (pl.col("all_agreement") * 100).round(2).alias("failures agreeing %"),
        pl.col("max_threshold_rel_error")
        .map_elements(lambda v: f"{v:.1e}", return_dtype=pl.String)
        .alias("threshold rel. error"),
    )
    _print_table(
        per_model,
        f"conformance with the published {fps}_fps results (rows whose detected, missed and"
        " undetectable counts all agree):",
    )


def _print_replication(run, options) -> None:
    """What `replicate icst2024` did: sizes, skipped models, conformance, the package's costs,
    protocol deltas."""
    import polars as pl

    from workbench.evaluation.headlines import protocol_deltas

    n_sims = run.tables["simulations"]["simulation"].n_unique()
    console.print(
        f"{run.out_dir}: {len(run.models)} models, {n_sims} simulations,"
        f" protocols {', '.join(options.protocols)}: "
        f"evaluation {run.evaluate_seconds:.2f} s, total {run.seconds:.2f} s"
    )
    for note in run.skipped:
        console.print(f"  skipped: {note}")
    if "conformance" in run.tables and run.tables["conformance"].height:
        _print_conformance(run.tables["conformance"], options.fps)
    if "package_costs" in run.tables:
        costs = run.tables["package_costs"]
        _print_table(
            costs.drop("method", "size", "variant", "script").with_columns(
                pl.col("seconds").round(1), pl.col("peak_mib").round(0)
            ),
            "the package's timing files (performance testing/, mprof: wall s, peak MiB)"
            + (
                " beside bench scorers (ms/frame):" if "bench_peak_rss_mb" in costs.columns else ":"
            ),
        )
    deltas = protocol_deltas(run.tables["summary"], "model")
    if deltas.height:
        _print_table(
            deltas.select("model", "benchmark", "delta_recall", "delta_f3"),
            "corrected - faithful (macro over simulations, mean over TTF and confidence levels):",
        )


replicate_app = typer.Typer(
    help="Re-derive published results from their replication packages.", no_args_is_help=True
)


@replicate_app.command("icst2024")
@guarded
def replicate_icst2024(
    data_dir: Path = typer.Argument(
        ...,
        help="Replication-package folder (shared/icst2024 or a clone of the upstream repository).",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder."),
    protocol: str = typer.Option(
        "both",
        "--protocol",
        help=PROTOCOL_HELP.replace(" (default)", "") + " Default both.",
    ),
    fps: int = typer.Option(
        35, "--fps", help="Fixed frame rate of the faithful protocol and of the rebuilt timestamps."
    ),
    off_track: str = typer.Option(
        "published",
        "--off-track",
        help=(
            "How the unpublished off-track runs are rebuilt: published (reproduce the published"
            " undetectable sets where held, else fit to the other simulations of the benchmark),"
            " fitted (that leave-one-out fit everywhere) or a run length in seconds (0 = one"
            " frame)."
        ),
    ),
    published: Path | None = typer.Option(
        None,
        "--published",
        help=(
            "Folder of the published results (t<conf>/<model>.csv, or a package folder with"
            " results/<fps>_fps); default DATA_DIR/results/<fps>_fps."
        ),
    ),
    model: list[str] = typer.Option(
        [], "--model", help="Only these models (score CSV stems; repeatable)."
    ),
    bench: Path | None = typer.Option(
        None,
        "--bench",
        help=(
            "bench_scorers.parquet of `workbench bench scorers` (or its folder): this machine's"
            " costs beside the package's timing files (DATA_DIR/performance testing)."
        ),
    ),
    confidence: str = CONFIDENCE_OPTION,
    ttf: str = TTF_OPTION,
    aggregation: str = AGGREGATION_OPTION,
    report: bool = typer.Option(
        True, "--report/--no-report", help="Write the HTML/Markdown report into OUT."
    ),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Evaluate the published score traces of the ICST 2024 paper with both protocols."""
    from workbench.pipeline.evaluate import protocols_of
    from workbench.pipeline.replicate import ReplicateOptions
    from workbench.pipeline.replicate import replicate_icst2024 as run_replication

    options = ReplicateOptions(
        protocols=protocols_of(protocol),
        fps=fps,
        off_track=off_track,
        published=published,
        models=tuple(model) if model else None,
        bench=bench,
        confidences=tuple(parse_float_list(confidence, "--confidence")),
        ttfs=tuple(parse_float_list(ttf, "--ttf")),
        aggregation=aggregation,
    )
    run = run_replication(data_dir, out, options, quiet=quiet)
    _print_replication(run, options)
    if report:
        _report_into(out)


@guarded
def report(
    results: Path = typer.Argument(..., help="Results folder written by evaluate or replicate."),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Where to write report.html and report.md (default: RESULTS)."
    ),
    max_timelines: int = typer.Option(
        24, "--max-timelines", help="At most this many run timelines in the gallery."
    ),
    failsafe: list[Path] | None = typer.Option(
        None,
        "--failsafe",
        help="JSON output of `workbench study failsafe --json` (repeatable): a fail-safe table.",
    ),
    comparisons: str = typer.Option(
        "paper",
        "--comparisons",
        help="Pairs in the comparisons table: 'paper' (the paper's methods and"
        " always_anomalous) or 'all'; comparisons.parquet always holds every pair.",
    ),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Self-contained HTML report (figures embedded) and its Markdown twin, from the Parquet tables."""  # noqa: E501 - command help; typer keeps line breaks
    from workbench.pipeline.report import ReportOptions, write_report

    result = write_report(
        results,
        ReportOptions(
            out_dir=out,
            max_timelines=max_timelines,
            failsafe=tuple(failsafe or ()),
            comparisons=comparisons,
        ),
        quiet=quiet,
    )
    console.print(f"{result.html}\n{result.markdown}")
    for note in result.notes:
        console.print(f"  note: {note}")


def register(app: typer.Typer) -> None:
    """Add `evaluate`, `replicate` (group) and `report` to the app."""
    app.command("evaluate")(evaluate)
    app.add_typer(replicate_app, name="replicate")
    app.command("report")(report)
