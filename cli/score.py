"""`workbench score LOG.mcap... --scorer NAME[:k=v,...] --out DIR`."""

from __future__ import annotations

from pathlib import Path

import typer

from workbench import defaults
from workbench.scoring.registry import scorer_help

from ._common import QUIET_OPTION, console, guarded

SCORER_HELP = scorer_help()  # every registered scorer (the registry imports no torch)


@guarded
def score(
    logs: list[Path] = typer.Argument(..., help="Simulation logs (.mcap); never modified."),
    scorer: list[str] = typer.Option(..., "--scorer", "-s", help=SCORER_HELP),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Folder of the derived logs (OUT/<log name>)."
    ),
    force: bool = typer.Option(False, "--force", help="Recompute scorers already in the output."),
    scores_only: bool = typer.Option(
        False,
        "--scores-only",
        help="Write a small OUT/<log>.scores.mcap sidecar (scores and a reference to the source) "
        "instead of a full derived log.",
    ),
    batch_size: int = typer.Option(
        defaults.SCORE_BATCH_SIZE, "--batch-size", help="Frames decoded and scored at once."
    ),
    executor: str = typer.Option(
        defaults.SCORE_EXECUTOR,
        "--executor",
        help="local (in-process), processes (a pool of one-thread workers on this machine) or "
        "ray (one task per log and scorer).",
    ),
    address: str | None = typer.Option(
        None, "--address", help="Ray cluster address (default: start a local Ray)."
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", help="With --executor processes: worker processes (default: the CPUs)."
    ),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Score every camera frame of each log and write derived logs with /uncertainty/<label> channels."""  # noqa: E501 - command help; typer keeps line breaks
    from workbench.pipeline.score import ScoreOptions, score_logs, stage_rates
    from workbench.scoring import parse_scorer_spec

    specs = [parse_scorer_spec(text) for text in scorer]
    options = ScoreOptions(
        out_dir=out,
        force=force,
        scores_only=scores_only,
        batch_size=batch_size,
        executor=executor,
        address=address,
        jobs=jobs,
    )
    results = score_logs(logs, specs, options, quiet=quiet)
    for result in results:
        done = ", ".join(result.computed) or "nothing new"
        extra = f"; up to date: {', '.join(result.skipped)}" if result.skipped else ""
        kept = f"; kept: {', '.join(result.kept)}" if result.kept else ""
        console.print(f"{result.output}: {result.n_frames} frames, scored {done}{extra}{kept}")
    rates = stage_rates(results)
    if rates:  # wall time; read and decode once per log for all scorers in-process
        stages = ", ".join(f"{stage} {rate:.0f}" for stage, rate in rates.items())
        console.print(f"frames/s per stage: {stages}")


def register(app: typer.Typer) -> None:
    """Add `score` to the app."""
    app.command("score")(score)
