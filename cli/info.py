"""`workbench info LOG.mcap [--json]`; without a log: where this installation's data is."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ._common import console, failure_count, guarded, plain


@guarded
def info(
    logs: list[Path] | None = typer.Argument(
        None, help="One or more .mcap logs (none: where this installation's data is)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output (a JSON list)."),
) -> None:
    """Channels, message counts, duration, measured fps, failures and metadata of logs;
    without a log, the version and where the schemas, sample logs and shipped models are."""
    from workbench.pipeline.info import log_info

    if not logs:
        show_installation(as_json)
        return
    summaries = [log_info(path) for path in logs]
    if as_json:
        typer.echo(json.dumps([s.to_dict() for s in summaries], indent=2, default=str))
        return
    for summary in summaries:
        _print_summary(summary)


def _print_summary(summary) -> None:  # noqa: ANN001 - a workbench.pipeline.info.LogSummary
    from rich.table import Table

    from workbench.pipeline.info import SIDECAR

    sim = summary.simulation
    size = f"{summary.size_bytes / 1e6:.2f} MB"
    console.print(f"[bold]{plain(summary.path)}[/]  ({size}, {summary.kind})", markup=True)
    if summary.source is not None:
        sha = str(summary.source.get("sha256", ""))[:12]
        console.print(f"  source {summary.source.get('path')}  (sha256 {sha}...)")
        _print_source_check(summary.source_check)
    details = (
        f"  benchmark {sim['benchmark']}  role {sim['role']}  origin {sim['origin']}  "
        f"track {sim['track'] or '-'}  condition {sim['condition'] or '-'}  "
        f"model {sim['driving_model'] or '-'}"
    )
    console.print(f"  simulation [cyan]{plain(sim['name'])}[/]{plain(details)}", markup=True)
    onsets = summary.failure_onset_frames
    if summary.kind == SIDECAR:
        failures = "failures: see the source log"
    elif summary.failures is None:
        failures = failure_count(None)
    else:
        more = " ..." if len(onsets) > 10 else ""
        failures = (
            f"{failure_count(summary.failures)} (off-track onsets at frames {onsets[:10]}{more})"
        )
    scored = " scored" if summary.kind == SIDECAR else ""
    console.print(
        f"  {summary.frames} frames{scored}, {summary.duration_s:.2f} s, "
        f"{summary.measured_fps:.2f} fps measured, {failures}"
    )
    table = Table("topic", "schema", "messages", box=None, pad_edge=False)
    for channel in summary.channels:
        table.add_row(channel.topic, channel.schema, str(channel.messages))
    console.print(table)
    for label, record in summary.scorers.items():
        config = json.dumps(record.get("config", {}))
        console.print(
            f"  scorer [magenta]{plain(label)}[/]: {plain(record.get('scorer'))} {plain(config)}",
            markup=True,
        )


def _print_source_check(check: dict | None) -> None:
    """A sidecar whose source log is gone or changed: its scores describe frames no longer there."""
    if check is None or check["state"] == "same":
        return
    if check["state"] == "missing":
        problem = "the source log is not there any more (moved or deleted)"
    else:
        problem = (
            f"the source log has changed since it was scored (sha256 now {check['sha256'][:12]}"
            "...): these scores describe the frames of the file it was"
        )
    console.print(f"  warning: {problem}; score the source log again")


def show_installation(as_json: bool) -> None:
    """Version and where the schemas, sample logs and shipped models are found."""
    from workbench.resources import installation

    found = installation()
    if as_json:
        typer.echo(json.dumps(found, indent=2))
        return
    where = plain(f"({found['layout']}: {found['package']})")
    console.print(f"[bold]workbench {found['version']}[/] {where}", markup=True)
    console.print(f"  schemas      {found['schemas']}  ({', '.join(found['schema_names'])})")
    logs = ", ".join(found["sample_log_names"])
    console.print(f"  sample logs  {found['sample_logs'] or '-'}  ({logs})")
    console.print(f"  models       {', '.join(found['shipped_models']) or '-'}")


def register(app: typer.Typer) -> None:
    """Add `info` to the app."""
    app.command("info")(info)
