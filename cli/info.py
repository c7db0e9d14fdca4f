"""`workbench info LOG.mcap [--json]`."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from cli._common import console, guarded


@guarded
def info(
    logs: list[Path] = typer.Argument(..., help="One or more .mcap logs."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output (a JSON list)."),
) -> None:
    """Channels, message counts, duration, measured fps, failures and metadata of logs."""
    from rich.table import Table

    from workbench.pipeline.info import log_info

    summaries = [log_info(path) for path in logs]
    if as_json:
        typer.echo(json.dumps([s.to_dict() for s in summaries], indent=2, default=str))
        return
    for summary in summaries:
        sim = summary.simulation
        console.print(f"[bold]{summary.path}[/]  ({summary.size_bytes / 1e6:.2f} MB)")
        console.print(
            f"  simulation [cyan]{sim['name']}[/]  benchmark {sim['benchmark']}  role {sim['role']}  "
            f"origin {sim['origin']}  track {sim['track'] or '-'}  condition {sim['condition'] or '-'}  "
            f"model {sim['driving_model'] or '-'}"
        )
        console.print(
            f"  {summary.frames} frames, {summary.duration_s:.2f} s, {summary.measured_fps:.2f} fps measured, "
            f"{summary.failures} failures (off-track onsets at frames {summary.failure_onset_frames[:10]}"
            f"{' ...' if summary.failures > 10 else ''})"
        )
        table = Table("topic", "schema", "messages", box=None, pad_edge=False)
        for channel in summary.channels:
            table.add_row(channel.topic, channel.schema, str(channel.messages))
        console.print(table)
        for label, record in summary.scorers.items():
            console.print(f"  scorer [magenta]{label}[/]: {record.get('scorer')} {json.dumps(record.get('config', {}))}")


def register(app: typer.Typer) -> None:
    """Add `info` to the app."""
    app.command("info")(info)
