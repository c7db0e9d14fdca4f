"""`workbench study failsafe`: a campaign with the online monitor watching and with its fail-safe
acting (``docs/failsafe.md``)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ._common import (
    CAMPAIGN_DRIVER_OPTION,
    MONITOR_FLAGS,
    ONLINE_THREADS_OPTION,
    QUIET_OPTION,
    console,
    err_console,
    guarded,
    message,
)
from ._monitor import (
    CALIBRATION_BENCHMARK_OPTION,
    CALIBRATION_METHOD_OPTION,
    CONFIDENCE_OPTION,
    FALLBACK_OPTION,
    MAX_STOP_OPTION,
    MIN_HOLD_OPTION,
    QUIET_PERIOD_OPTION,
    RELEASE_CONFIDENCE_OPTION,
    SAFE_SPEED_OPTION,
    monitor_options,
)

TRIGGER_OPTION = typer.Option(
    "monitor",
    "--trigger",
    help="What engages the fail-safe: 'monitor' (its alarm), or a reference a monitor must "
    "beat: 'condition' (the logged condition intensity reaches --condition-level) or "
    "'random' (seeded random times, --handover-share of the time).",
)
CONDITION_LEVEL_OPTION = typer.Option(
    None,
    "--condition-level",
    help="With --trigger condition: the intensity it engages at (default: the median "
    "intensity at the monitor's first alarm in the anomalous baseline runs, printed).",
)
HANDOVER_SHARE_OPTION = typer.Option(
    None,
    "--handover-share",
    help="With --trigger random: the share of the driving time the fail-safe is engaged.",
)

study_app = typer.Typer(
    help="Studies over campaigns (the fail-safe in the loop).", no_args_is_help=True
)


def _print_totals(study, out) -> None:
    from rich.table import Table

    from workbench.report.failsafe_cost import mode_label
    from workbench.report.sections import seconds_text

    table = Table(
        "role", "runs", "failures without", "failures with", "prevented", "caused",
        "interventions", "engaged s", "km", "stranded", "latency p50 ms", "p99 ms", "frame ms",
    )  # fmt: skip
    for row in study.totals().iter_rows(named=True):
        table.add_row(
            row["role"], str(row["runs"]), str(row["failures_without"]),
            str(row["failures_with"]), str(row["prevented"]), str(row["caused"]),
            str(row["interventions"]), f"{row['intervention_s']:.1f}", f"{row['km']:.2f}",
            str(row["stranded"]), f"{row['latency_ms_p50']:.1f}", f"{row['latency_ms_p99']:.1f}",
            f"{row['frame_period_ms']:.0f}",
        )  # fmt: skip
    out.print(table)
    s = study.summary
    lead, rate = s["lead_time_s"], s["nominal_false_alarm_rate"]
    out.print(
        f"{mode_label(s)}: prevented "
        f"{s['prevented']} of {s['failures_without']} failures, caused {s['caused']}; "
        f"{s['nominal_interventions']} interventions over {s['nominal_km']:.2f} nominal km; "
        f"lead time p50 {seconds_text(lead['p50'])} s ({lead['unwarned']} unwarned); "
        f"false-alarm rate {rate} on {s['held_out_nominal_windows']} held-out nominal windows "
        f"(alpha {s['alpha']:.4g}); threshold {s['threshold']:.4g} ({s['monitor']}, "
        f"{s['calibration_method']}); table {study.table_path}; {study.seconds:.0f} s"
    )
    _print_cost(study, out)
    _print_worst(study, out)


def _print_worst(study, out) -> None:
    """The `view --pair` command of the run the fail-safe did worst on."""
    worst = study.worst_run()
    if worst is None:
        return
    row, base, acted = worst
    out.print(
        f"worst run: {row['simulation']} ({row['failures_with']} failures with the fail-safe,"
        f" {row['intervention_s']:.1f} s handed over); side by side:"
    )
    out.print(f"  workbench view {base} {acted} --pair", soft_wrap=True, highlight=False)


def _json_errors(func):
    """With ``--json``, an error is also one JSON object on stdout, ``{"error": {type,
    message, exit_code}}``: a pipeline reading stdout gets it, not nothing."""
    import functools

    from workbench.errors import WorkbenchError

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except WorkbenchError as error:
            if kwargs.get("as_json"):
                payload = {"type": type(error).__name__, "message": message(error, MONITOR_FLAGS)}
                typer.echo(json.dumps({"error": {**payload, "exit_code": error.exit_code}}))
            raise

    return wrapper


@study_app.command("failsafe")
@guarded(flags=MONITOR_FLAGS)
@_json_errors
def failsafe(
    campaign: Path = typer.Option(..., "--campaign", help="Campaign TOML (campaigns/README.md)."),
    monitor: str = typer.Option(
        ..., "--monitor", help="Scorer of the online monitor (NAME[:k=v,...])."
    ),
    calibration: Path = typer.Option(
        ...,
        "--calibration",
        help="`workbench evaluate` results folder with the scorer's thresholds.",
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Folder for baseline/ and failsafe/ logs and failsafe.parquet."
    ),
    confidence: float = CONFIDENCE_OPTION,
    calibration_benchmark: str | None = CALIBRATION_BENCHMARK_OPTION,
    calibration_method: str = CALIBRATION_METHOD_OPTION,
    mode: str = typer.Option("slow", "--failsafe", help="slow, stop or handover."),
    fallback: str = FALLBACK_OPTION,
    safe_speed: float = SAFE_SPEED_OPTION,
    quiet_period: float = QUIET_PERIOD_OPTION,
    release_confidence: float = RELEASE_CONFIDENCE_OPTION,
    min_hold: float = MIN_HOLD_OPTION,
    max_stop: float = MAX_STOP_OPTION,
    trigger: str = TRIGGER_OPTION,
    condition_level: float | None = CONDITION_LEVEL_OPTION,
    handover_share: float | None = HANDOVER_SHARE_OPTION,
    baseline: Path | None = typer.Option(
        None,
        "--baseline",
        help="Folder of the baseline runs (default OUT/baseline); studies of several modes on "
        "one campaign can share it.",
    ),
    only: list[str] | None = typer.Option(
        None, "--only", help="Only runs whose name contains this text (repeatable: any of them)."
    ),
    as_json: bool = typer.Option(
        False, "--json", help="Print one JSON object {summary, runs} on stdout (tables: stderr)."
    ),
    threads: int = ONLINE_THREADS_OPTION,
    driver: str | None = CAMPAIGN_DRIVER_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Record every run of a campaign with the monitor watching and with its fail-safe acting,
    and tabulate what changed."""
    from workbench.errors import UsageError
    from workbench.pipeline.study_failsafe import failsafe_study
    from workbench.sim.campaign import load_campaign

    options = monitor_options(
        monitor=monitor,
        calibration=calibration,
        confidence=confidence,
        calibration_benchmark=calibration_benchmark,
        failsafe=mode,
        safe_speed=safe_speed,
        quiet_period=quiet_period,
        release_confidence=release_confidence,
        min_hold=min_hold,
        max_stop=max_stop,
        fallback=fallback,
        calibration_method=calibration_method,
        trigger=trigger,
        condition_level=condition_level,
        handover_share=handover_share,
    )
    runs = [
        r
        for r in load_campaign(campaign, driver=driver)
        if not only or any(text in r.name for text in only)
    ]
    if not runs:
        raise UsageError(f"{campaign}: no run matches --only {' '.join(only or [])}")
    for run in runs:
        options.check_cruise(run.episode.speed)
    config = options.failsafe_config()
    assert config is not None
    study = failsafe_study(
        runs, options.build_with, config, out, baseline_dir=baseline, threads=threads, quiet=quiet
    )  # a fresh monitor per run
    if as_json:
        if not quiet:
            _print_totals(study, err_console)
        typer.echo(json.dumps(study.to_json(), indent=1, allow_nan=False))
        return
    _print_totals(study, console)


def _print_cost(study, out) -> None:
    """The trigger's setting and the cost of the anomalous runs by the baseline's outcome."""
    s = study.summary
    if s.get("trigger") == "condition":
        out.print(f"condition trigger: engages at intensity {s['condition_level']:.3f}")
    elif s.get("trigger") == "random":
        out.print(f"random trigger: engaged {s['handover_share_target']:.3f} of the time asked")
    for group in ("anomalous_failing", "anomalous_failure_free"):
        g = s[group]
        share, added = g["handover_share"], g["added_time_share"]
        out.print(
            f"{group.replace('_', ' ')}: {g['runs']} runs, {g['km']:.2f} km, "
            f"{g['interventions']} interventions, {g['handover_s']:.0f} s handed over"
            + ("" if share is None else f" ({100 * share:.0f} % of the time driven)")
            + ("" if added is None else f", trips {100 * added:+.0f} % longer")
        )


def register(app: typer.Typer) -> None:
    """Add the `study` group to the app."""
    app.add_typer(study_app, name="study")
