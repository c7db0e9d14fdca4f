"""`workbench info LOG.mcap [--json]`; without a log: where this installation's data is."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ._common import console, failure_count, guarded


@guarded
def info(
    logs: list[Path] | None = typer.Argument(
        None, help="One or more .mcap logs (none: where this installation's data is)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output (a JSON list)."),
) -> None:
    """Channels, message counts, duration, measured fps, failures and metadata of logs;
    without a log, the version and where the schemas, sample logs and shipped models are."""
    from rich.table import Table

    from workbench.pipeline.info import log_info

    if not logs:
        show_installation(as_json)
        return
    summaries = [log_info(path) for path in logs]
    if as_json:
        typer.echo(json.dumps([s.to_dict() for s in summaries], indent=2, default=str))
        return
    for summary in summaries:
        sim = summary.simulation
        console.print(f"[bold]{summary.path}[/]  ({summary.size_bytes / 1e6:.2f} MB)")
        console.print(
            f"  simulation [cyan]{sim['name']}[/]  benchmark {sim['benchmark']}  "
            f"role {sim['role']}  origin {sim['origin']}  track {sim['track'] or '-'}  "
            f"condition {sim['condition'] or '-'}  model {sim['driving_model'] or '-'}"
        )
        onsets = summary.failure_onset_frames
        where = (
            f" (off-track onsets at frames {onsets[:10]}{' ...' if len(onsets) > 10 else ''})"
            if summary.failures is not None
            else ""
        )
        console.print(
            f"  {summary.frames} frames, {summary.duration_s:.2f} s, "
            f"{summary.measured_fps:.2f} fps measured, {failure_count(summary.failures)}{where}"
        )
        table = Table("topic", "schema", "messages", box=None, pad_edge=False)
        for channel in summary.channels:
            table.add_row(channel.topic, channel.schema, str(channel.messages))
        console.print(table)
        for label, record in summary.scorers.items():
            console.print(
                f"  scorer [magenta]{label}[/]: {record.get('scorer')} "
                f"{json.dumps(record.get('config', {}))}"
            )


def show_installation(as_json: bool) -> None:
    """Version and where the schemas, sample logs and shipped models are found."""
    from workbench.resources import installation

    found = installation()
    if as_json:
        typer.echo(json.dumps(found, indent=2))
        return
    console.print(f"[bold]workbench {found['version']}[/] ({found['layout']}: {found['package']})")
    console.print(f"  schemas      {found['schemas']}  ({', '.join(found['schema_names'])})")
    logs = ", ".join(found["sample_log_names"])
    console.print(f"  sample logs  {found['sample_logs'] or '-'}  ({logs})")
    console.print(f"  models       {', '.join(found['shipped_models']) or '-'}")


def register(app: typer.Typer) -> None:
    """Add `info` to the app."""
    app.command("info")(info)
