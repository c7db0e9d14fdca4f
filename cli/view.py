"""`workbench view LOG.mcap...`: replay logs in rerun.

``workbench view LOG.mcap... [--results DIR] [--confidence C] [--save OUT.rrd | --spawn | --serve]``
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ._common import QUIET_OPTION, console, failure_count, guarded, plain

if TYPE_CHECKING:
    from workbench.pipeline.view import RecordingSummary

# the options of `view` (module constants: one line each in the command's signature)
LOGS = typer.Argument(..., help="Simulation or derived logs (.mcap); one recording each.")
SAVE = typer.Option(
    None,
    "--save",
    help="Write OUT.rrd (one log) or one <simulation>.rrd per log into a folder (the default: "
    "LOG.rrd beside each log).",
)
SPAWN = typer.Option(False, "--spawn", help="Open the native rerun viewer (bound to 127.0.0.1).")
SERVE = typer.Option(False, "--serve", help="Serve the web viewer on 127.0.0.1 until Ctrl-C.")
RESULTS = typer.Option(
    None,
    "--results",
    help="Evaluation results folder (thresholds.parquet); default: fit thresholds on the nominal "
    "logs given.",
)
CONFIDENCE = typer.Option(0.999, "--confidence", help="Confidence level of the thresholds drawn.")
PROTOCOL = typer.Option(
    None,
    "--protocol",
    help="Protocol of the thresholds to take from --results when it holds several (default: "
    "corrected).",
)
SCORERS = typer.Option(
    None,
    "--scorers",
    help="Comma-separated scorer labels to show (default: every /uncertainty channel).",
)
HALF_WIDTH = typer.Option(
    None,
    "--half-width",
    help="Road half-width (m) for logs whose metadata has none (default 3).",
)
PAIR = typer.Option(
    False,
    "--pair",
    help="Two logs of one spec (a fail-safe study's baseline and fail-safe runs, two drivers) "
    "as one recording, side by side on one timeline.",
)
ALIGN = typer.Option(
    "distance",
    "--align",
    help="--pair: line the runs up by distance driven (from /vehicle/speed) or by time.",
)
PORT = typer.Option(
    None,
    "--port",
    min=1,
    max=65535,
    help="gRPC port of the viewer (--spawn/--serve; default: a free one).",
)
WEB_PORT = typer.Option(
    None,
    "--web-port",
    min=1,
    max=65535,
    help="HTTP port of the web viewer (--serve; default: a free one).",
)


@guarded(flags={"out": "--save"})
def view(
    logs: list[Path] = LOGS,
    save: Path | None = SAVE,
    spawn: bool = SPAWN,
    serve: bool = SERVE,
    results: Path | None = RESULTS,
    confidence: float = CONFIDENCE,
    protocol: str | None = PROTOCOL,
    scorers: str | None = SCORERS,
    half_width: float | None = HALF_WIDTH,
    pair: bool = PAIR,
    align: str = ALIGN,
    port: int | None = PORT,
    web_port: int | None = WEB_PORT,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Replay logs in rerun: camera (with attention maps), scores with thresholds, steering, CTE,
    failures, alarms and detection windows on one timeline."""
    from workbench.errors import UsageError
    from workbench.pipeline.view import ViewRequest
    from workbench.pipeline.view import view as run_view
    from workbench.viz.timeline import DEFAULT_ROAD_HALF_WIDTH_M, ViewConfig

    if sum([save is not None, spawn, serve]) > 1:
        raise UsageError("view: choose one of --save, --spawn and --serve")
    mode = "spawn" if spawn else "serve" if serve else "save"
    config = ViewConfig(
        confidence=confidence,
        default_half_width_m=DEFAULT_ROAD_HALF_WIDTH_M if half_width is None else half_width,
    )
    request = ViewRequest(
        logs=tuple(logs),
        mode=mode,
        out=save,
        results=results,
        protocol=protocol,
        config=config,
        grpc_port=port,
        web_port=web_port,
        pair=pair,
        align=align,
        scorers=None
        if scorers is None
        else tuple(x.strip() for x in scorers.split(",") if x.strip()),
    )
    result = run_view(request, quiet=quiet)
    for note in result.notes:
        console.print(f"[yellow]note:[/] {plain(note)}", markup=True)
    for rec in result.recordings:
        console.print(
            f"[cyan]{plain(rec.name)}[/] {plain(_describe(rec, confidence))}", markup=True
        )
    written = ", ".join(map(str, result.outputs))
    where = {
        "save": f"wrote {written}",
        "spawn": f"sent to the native viewer at {result.url}",
        "serve": f"web viewer at {result.url}",
    }[mode]
    made = "one recording of the pair" if pair else f"{len(result.recordings)} recording(s)"
    console.print(f"{where}: {made} in {result.seconds:.2f} s")
    if mode == "serve" and result.viewer is not None:
        console.print("serving until Ctrl-C")
        result.viewer.wait()


def _describe(rec: RecordingSummary, confidence: float) -> str:
    """One line per recording (after its name): frames, failures, thresholds drawn, alarms,
    road half-width."""
    thresholds = (
        ", ".join(f"{label} {t.value:.4g}" for label, t in rec.thresholds.items()) or "none"
    )
    alarms = ", ".join(f"{label} {n}" for label, n in rec.alarm_starts.items()) or "-"
    attention = (
        f", attention {sum(rec.attention_images.values())} images" if rec.attention_images else ""
    )
    return (
        f"({rec.role}, {rec.benchmark}): {rec.frames} frames{attention}, "
        f"{failure_count(rec.failures)}, thresholds @ {confidence:g}: {thresholds}; "
        f"alarms started: {alarms}; "
        f"road half-width {rec.half_width_m:g} m ({rec.half_width_source})"
    )


def register(app: typer.Typer) -> None:
    """Add `view` to the app."""
    app.command("view")(view)
