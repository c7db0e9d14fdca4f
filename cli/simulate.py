"""`workbench simulate`: record closed-loop runs of the built-in lane-keeping simulator."""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import QUIET_OPTION, console, guarded


@guarded
def simulate(
    out: Path = typer.Option(..., "--out", "-o", help="The .mcap log to write (a folder with --campaign)."),
    driver: str | None = typer.Option(None, help="'expert' (default) or the path of a trained model (checkpoint or ensemble folder)."),
    track: str | None = typer.Option(None, help="lake (default), twisty, oval, or seed:<n>."),
    condition: str | None = typer.Option(None, help="nominal (default), fog, rain, snow, night, combined with '+', each with :0.4 or :ramp(0,1)."),
    laps: float | None = typer.Option(None, help="Run length in laps (default 1)."),
    duration: float | None = typer.Option(None, "--duration", help="Run length in seconds, instead of laps."),
    seed: int | None = typer.Option(None, help="Seed of the driver noise and the weather particles (default 0)."),
    fps: float | None = typer.Option(None, help="Frames per second (default 20)."),
    direction: str | None = typer.Option(None, help="normal (default) or reverse."),
    speed: float | None = typer.Option(None, help="Cruising speed in m/s (default 8)."),
    recovery_every: float | None = typer.Option(None, "--recovery-every", help="Displace the car off centre every so many seconds (recovery training data)."),
    name: str | None = typer.Option(None, help="Simulation name (default: the --out file name without .mcap)."),
    benchmark: str | None = typer.Option(None, help="Benchmark of the run (default 'workbench')."),
    role: str | None = typer.Option(None, help="nominal or anomalous (default: nominal for the nominal condition, anomalous otherwise)."),
    campaign: Path | None = typer.Option(None, "--campaign", help="A campaign TOML (see campaigns/README.md): record all its runs into the --out folder, skipping those already recorded."),
    force: bool = typer.Option(False, "--force", help="With --campaign: record again runs that are already recorded."),
    executor: str = typer.Option("local", "--executor", help="With --campaign: local (in-process) or ray (one task per run)."),
    address: str | None = typer.Option(None, "--address", help="With --executor ray: the cluster address (default: a local Ray)."),
    monitor: str | None = typer.Option(None, "--monitor", help="Score every frame online with this scorer (NAME[:k=v,...], as in `workbench score`) and raise alarms."),
    calibration: Path | None = typer.Option(None, "--calibration", help="With --monitor: a `workbench evaluate` results folder holding the scorer's thresholds."),
    confidence: float = typer.Option(0.999, "--confidence", help="With --monitor: confidence level of the threshold."),
    calibration_benchmark: str | None = typer.Option(None, "--calibration-benchmark", help="With --monitor: which benchmark's threshold (needed when the folder has several)."),
    failsafe: str | None = typer.Option(None, "--failsafe", help="With --monitor: act on alarms, 'slow' (to --safe-speed) or 'stop'; resume after --quiet-period."),
    safe_speed: float = typer.Option(3.0, "--safe-speed", help="With --failsafe slow: speed while an alarm is on, m/s."),
    quiet_period: float = typer.Option(2.0, "--quiet-period", help="With --failsafe: seconds without alarm before cruising again."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Drive the built-in simulator in closed loop and record the run(s) as MCAP logs."""
    from workbench.errors import UsageError
    from workbench.pipeline import simulate as pipeline

    per_run = {
        "driver": driver, "track": track, "condition": condition, "laps": laps, "duration_s": duration,
        "seed": seed, "fps": fps, "direction": direction, "speed": speed,
        "recovery_every_s": recovery_every, "name": name, "benchmark": benchmark, "role": role,
    }
    given = {k: v for k, v in per_run.items() if v is not None}
    if campaign is not None and monitor is not None:
        raise UsageError("--monitor runs one simulation; for a campaign with and without the fail-safe use `workbench study failsafe`")
    if campaign is not None:
        if given:
            raise UsageError(f"--campaign takes the runs from the file; drop {', '.join('--' + k.replace('_s', '').replace('_', '-') for k in given)}")
        runs = pipeline.load_campaign(campaign)
        done = pipeline.simulate_campaign(runs, out, quiet=quiet, force=force, executor=executor, address=address)
        failures = sum(r.episode.failures for r in done.runs if r.episode)
        console.print(
            f"campaign {campaign}: {len(done.runs)} runs into {out}: {done.count('recorded')} recorded, "
            f"{done.count('replaced')} re-recorded (spec changed), {done.count('skipped')} already there; "
            f"{failures} failures in the recorded runs; {done.seconds:.1f} s"
        )
        return
    if executor != "local" or address is not None:
        raise UsageError("--executor and --address apply to --campaign runs only")
    if out.suffix != ".mcap":
        raise UsageError(f"--out {out}: expected a .mcap file (or use --campaign FILE --out DIR)")
    data = dict(given)
    data.setdefault("role", "nominal" if (condition or "nominal").strip().lower() == "nominal" else "anomalous")
    data.setdefault("name", out.stem)
    runs = pipeline.parse_campaign({"runs": [data]}, Path.cwd(), where="simulate", name_groups=False)
    monitors = []
    if monitor is not None:
        if calibration is None:
            raise UsageError("--monitor needs --calibration RESULTS_DIR (thresholds from `workbench evaluate`)")
        from workbench.pipeline.monitor import build_monitor

        monitors.append(
            build_monitor(
                monitor, calibration, confidence, benchmark=calibration_benchmark, failsafe=failsafe, safe_speed=safe_speed, quiet_s=quiet_period
            )
        )
    elif failsafe is not None or calibration is not None:
        raise UsageError("--calibration and --failsafe go with --monitor SCORER")
    result = pipeline.simulate(runs[0], out, quiet=quiet, monitors=monitors)
    for online in monitors:
        report = online.report
        console.print(
            f"monitor {online.label}: threshold {online.config.threshold:.4g} (confidence {confidence}), "
            f"{report.alarms} alarms over {report.alarm_frames} frames, {report.interventions} fail-safe interventions; "
            f"latency p50 {report.latency_ms_p50:.1f} ms, p99 {report.latency_ms_p99:.1f} ms per frame "
            f"(frame period {report.frame_period_ms:.0f} ms)"
        )
    ep = result.episode
    assert ep is not None
    truncated = " (stopped at the frame cap)" if ep.truncated else ""
    console.print(
        f"wrote {out}: {ep.frames} frames, {ep.laps:.2f} laps, {ep.failures} failures, mean |cte| "
        f"{ep.mean_abs_cte:.2f} m{truncated}; {result.seconds:.1f} s ({result.fps:.0f} frames/s)"
    )


def register(app: typer.Typer) -> None:
    """Add the `simulate` command to the app."""
    app.command("simulate")(simulate)
