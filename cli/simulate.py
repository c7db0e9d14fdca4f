"""`workbench simulate`: record closed-loop runs of the built-in lane-keeping simulator.

``simulate --out RUN.mcap ...`` records one run; ``simulate campaign FILE --out DIR`` records
the runs of a campaign (the hidden alias ``simulate --campaign FILE`` was dropped: one spelling
per command).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from ._common import (
    CAMPAIGN_DRIVER_OPTION,
    MONITOR_FLAGS,
    ONLINE_THREADS_OPTION,
    QUIET_OPTION,
    console,
    guarded,
)
from ._monitor import monitor_options, with_monitor_flags

simulate_app = typer.Typer(no_args_is_help=False)

# the options of one run (module constants: one line each in the command's signature)
OUT = typer.Option(
    None, "--out", "-o", help="The .mcap log to write (without it the run is driven, not recorded)."
)
DRIVER = typer.Option(
    None, help="'expert' (default) or the path of a trained model (checkpoint or ensemble folder)."
)
TRACK = typer.Option(None, help="lake (default), twisty, oval, or seed:<n>.")
CONDITION = typer.Option(
    None,
    help="nominal (default), fog, rain, snow, night, or a camera fault (noise, overexposure, "
    "underexposure, jpeg, pixelate, motion_blur, defocus, glare, lens_dirt, camera_shift, "
    "camera_tilt, faded_markings, low_contrast, shadow, frame_drop, latency), combined with "
    "'+', each with :0.4 or :ramp(0,1).",
)
LAPS = typer.Option(None, help="Run length in laps (default 1).")
DURATION = typer.Option(None, "--duration", help="Run length in seconds, instead of laps.")
SEED = typer.Option(None, help="Seed of the driver noise and the weather particles (default 0).")
FPS = typer.Option(None, help="Frames per second (default 20).")
DIRECTION = typer.Option(None, help="normal (default) or reverse.")
SPEED = typer.Option(None, help="Cruising speed in m/s (default 8).")
RECOVERY_EVERY = typer.Option(
    None,
    "--recovery-every",
    help="Displace the car off centre every so many seconds (recovery training data).",
)
NAME = typer.Option(None, help="Simulation name (default: the --out file name without .mcap).")
BENCHMARK = typer.Option(None, help="Benchmark of the run (default 'workbench').")
ROLE = typer.Option(
    None, help="nominal or anomalous (default: nominal for the nominal condition, else anomalous)."
)


def _force_option(help_: str = "Record again runs that are already recorded.") -> bool:
    return typer.Option(False, "--force", help=help_)


EXECUTOR = typer.Option("local", "--executor", help="local (in-process) or ray (one task per run).")
ADDRESS = typer.Option(
    None, "--address", help="With --executor ray: the cluster address (default: a local Ray)."
)


def _record_campaign(
    file: Path,
    out: Path,
    *,
    quiet: bool,
    force: bool,
    executor: str,
    address: str | None,
    threads: int,
    driver: str | None = None,
) -> None:
    from workbench.pipeline.simulate import simulate_campaign
    from workbench.sim.campaign import load_campaign

    runs = load_campaign(file, driver=driver)
    done = simulate_campaign(
        runs, out, quiet=quiet, force=force, executor=executor, address=address, threads=threads
    )
    failures = sum(r.episode.failures for r in done.runs if r.episode)
    console.print(
        f"campaign {file}: {len(done.runs)} runs into {out}: {done.count('recorded')} recorded, "
        f"{done.count('replaced')} re-recorded (spec changed), "
        f"{done.count('repaired')} re-recorded (unreadable), {done.count('skipped')} already "
        f"there; {failures} failures in the recorded runs; {done.seconds:.1f} s"
    )


def _refuse_run_options(given: dict[str, object], why: str) -> None:
    from workbench.errors import UsageError

    if given:
        flags = ", ".join("--" + k.removesuffix("_s").replace("_", "-") for k in given)
        raise UsageError(f"{why}; drop {flags}")


def _print_run(out: Path | None, result, monitors: list, confidence: float) -> None:
    for online in monitors:
        report = online.report
        console.print(
            f"monitor {online.label}: threshold {online.config.threshold:.4g} (confidence "
            f"{confidence}), {report.alarms} alarms ({report.alarm_frames} of {report.frames} "
            "monitored frames in alarm), "
            f"{report.interventions} fail-safe interventions"
            f"{' (stranded: the run ended in a stop)' if report.stranded else ''}; latency p50 "
            f"{report.latency_ms_p50:.1f} ms, p99 {report.latency_ms_p99:.1f} ms per frame "
            f"(frame period {report.frame_period_ms:.0f} ms)"
        )
    ep = result.episode
    truncated = " (stopped at the frame cap)" if ep.truncated else ""
    where = f"wrote {out}" if out is not None else "drove the run (not recorded: no --out)"
    console.print(
        f"{where}: {ep.frames} frames, {ep.laps:.2f} laps, {ep.failures} failures, mean |cte| "
        f"{ep.mean_abs_cte:.2f} m{truncated}; {result.seconds:.1f} s ({result.fps:.0f} frames/s)"
    )


@simulate_app.callback(invoke_without_command=True)
@guarded(flags=MONITOR_FLAGS)
@with_monitor_flags
def simulate(
    ctx: typer.Context,
    out: Path | None = OUT,
    driver: str | None = DRIVER,
    track: str | None = TRACK,
    condition: str | None = CONDITION,
    laps: float | None = LAPS,
    duration: float | None = DURATION,
    seed: int | None = SEED,
    fps: float | None = FPS,
    direction: str | None = DIRECTION,
    speed: float | None = SPEED,
    recovery_every: float | None = RECOVERY_EVERY,
    name: str | None = NAME,
    benchmark: str | None = BENCHMARK,
    role: str | None = ROLE,
    force: bool = _force_option("Replace an existing --out file."),
    monitor_flags: dict[str, Any] | None = None,  # the flags of SIMULATE_FLAGS, as one dict
    threads: int = ONLINE_THREADS_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Drive the built-in simulator in closed loop and record the run as an MCAP log
    (`simulate campaign FILE` records the runs of a campaign)."""
    from workbench.errors import UsageError
    from workbench.pipeline.simulate import guard_run_output
    from workbench.pipeline.simulate import simulate as record
    from workbench.sim.campaign import parse_campaign

    per_run = {
        "driver": driver, "track": track, "condition": condition, "laps": laps,
        "duration_s": duration, "seed": seed, "fps": fps, "direction": direction, "speed": speed,
        "recovery_every_s": recovery_every, "name": name, "benchmark": benchmark, "role": role,
    }  # fmt: skip
    given = {k: v for k, v in per_run.items() if v is not None}
    if ctx.invoked_subcommand is not None:  # `simulate campaign ...` has options of its own
        _refuse_run_options(given, f"`simulate {ctx.invoked_subcommand}` reads the runs of a file")
        return
    if out is not None and out.suffix != ".mcap":
        raise UsageError(
            f"--out {out}: expected a .mcap file (or use `simulate campaign FILE --out DIR`)"
        )
    assert monitor_flags is not None  # with_monitor_flags passes them
    # a release threshold only with a fail-safe to release
    release = monitor_flags["release_confidence"] if monitor_flags["failsafe"] else None
    options = monitor_options(**{**monitor_flags, "release_confidence": release})
    data = {"name": out.stem if out is not None else "run", **given}
    runs = parse_campaign({"runs": [data]}, Path.cwd(), where="simulate", name_groups=False)
    options.check_cruise(runs[0].episode.speed)
    if out is not None:
        guard_run_output(out, force=force)
    monitors = [options.build()] if options.enabled else []
    result = record(runs[0], out, quiet=quiet, monitors=monitors, threads=threads)
    _print_run(out, result, monitors, options.confidence)


@simulate_app.command("campaign")
@guarded(flags=MONITOR_FLAGS)
def campaign(
    file: Path = typer.Argument(..., help="A campaign TOML (see campaigns/README.md)."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder of the runs' logs."),
    force: bool = _force_option(),
    executor: str = EXECUTOR,
    address: str | None = ADDRESS,
    threads: int = ONLINE_THREADS_OPTION,
    driver: str | None = CAMPAIGN_DRIVER_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Record every run of a campaign into the --out folder, skipping those already recorded
    with the same spec (an interrupted campaign resumes where it stopped)."""
    _record_campaign(
        file,
        out,
        quiet=quiet,
        force=force,
        executor=executor,
        address=address,
        threads=threads,
        driver=driver,
    )


def register(app: typer.Typer) -> None:
    """Add the `simulate` command (and its `campaign` subcommand) to the app."""
    app.add_typer(simulate_app, name="simulate")
