"""`workbench report DIR`: HTML + Markdown report from a results folder's Parquet tables."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, LogFormatError, link_loop, no_such
from workbench.report import COMPARISONS

BENCH_SCORERS = "bench_scorers"
REQUIRED = ("summary", "thresholds", "failures", "frames")
OPTIONAL = (
    "comparisons",
    "auc",
    "simulations",
    "conformance",
    "windows",
    "alarms",
    "margins",
    "operating_points",
)
FIGURE_DIR = "report_figures"


@dataclass(frozen=True)
class ReportOptions:
    """Where to write and how much to draw.

    Attributes:
        out_dir: folder of ``report.html``, ``report.md`` and ``report_figures/`` (default: the
            results folder).
        max_timelines: at most this many timelines (one per anomalous simulation and method).
        failsafe: JSON outputs of ``study failsafe --json``, one row each in a fail-safe table.
        comparisons: ``paper`` (the paper's methods and always_anomalous) or ``all`` pairs in
            the report's comparisons table.
    """

    out_dir: Path | None = None
    max_timelines: int = 24
    failsafe: tuple[Path, ...] = ()
    comparisons: str = "paper"

    def __post_init__(self) -> None:
        if self.max_timelines < 0:
            raise ConfigError(f"max_timelines must be >= 0, got {self.max_timelines}")
        if self.comparisons not in COMPARISONS:
            raise ConfigError(
                f"comparisons must be one of {', '.join(COMPARISONS)}, got {self.comparisons!r}"
            )


@dataclass
class ReportResult:
    html: Path
    markdown: Path
    figures: list[Path]
    notes: list[str] = field(default_factory=list)


def read_failsafe_summary(path: str | Path, *, complete: bool = True) -> dict[str, Any]:
    """The ``summary`` of a ``study failsafe --json`` output; ``complete=False`` for a reader
    that only passes it on (the benchmark study's record), not one that renders it.

    Raises:
        LogFormatError: the file is missing, not JSON, or has no summary with a ``mode`` (and,
            when ``complete``, every key the report reads).
    """
    path = Path(path)
    try:
        summary = json.loads(path.read_text())["summary"]
    except OSError as error:
        if not isinstance(error, FileNotFoundError) and link_loop(path) is None:
            raise LogFormatError(f"{path}: cannot read it ({error.strerror})") from None
        raise LogFormatError(f"{no_such(path)} (expected `study failsafe --json` output)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise LogFormatError(
            f"{path}: not the JSON of `study failsafe --json` ({{summary, runs}}): {exc}"
        ) from None
    if not isinstance(summary, dict) or "mode" not in summary:
        raise LogFormatError(f"{path}: its 'summary' has no 'mode' (not a fail-safe study)")
    from workbench.report.sections import missing_failsafe_keys

    missing = missing_failsafe_keys(summary) if complete else []
    if missing:
        raise LogFormatError(
            f"{path}: its 'summary' lacks {', '.join(missing)} (written by an older "
            "`study failsafe`, or edited); run the study again with --json"
        )
    return summary


def remove_report(folder: str | Path) -> list[Path]:
    """Remove the report in ``folder`` (``report.html``, ``report.md``, ``report_figures/``),
    which an evaluation writing new results there makes stale: it describes the run before.
    Returns what was removed."""
    folder = Path(folder)
    gone = [p for p in (folder / "report.html", folder / "report.md") if p.is_file()]
    figures = folder / FIGURE_DIR
    if figures.is_dir():
        gone += sorted(figures.glob("*.png"))
    for path in gone:
        path.unlink()
    if figures.is_dir() and not any(figures.iterdir()):
        figures.rmdir()
    return gone


def write_report(
    results_dir: str | Path, options: ReportOptions | None = None, *, quiet: bool = True
) -> ReportResult:
    """Read the tables of ``results_dir`` and write the report (atomically, file by file).

    Raises:
        LogFormatError: a required table is missing or unreadable.
    """
    from workbench.benchmarking import with_unit_costs
    from workbench.evaluation.protocols import canonical_protocols
    from workbench.io.tables import has_table, read_run, read_table
    from workbench.progress import progress_bar
    from workbench.report.render import build_report

    options = options or ReportOptions()
    results_dir = Path(results_dir)
    out = options.out_dir or results_dir
    with progress_bar(3, "report", quiet=quiet) as advance:
        run = read_run(results_dir)
        # a table left over from an earlier run into the same folder is not this run's
        listed = set(run.get("tables", OPTIONAL))
        tables = {name: read_table(results_dir, name) for name in REQUIRED}
        tables.update(
            {
                name: read_table(results_dir, name)
                for name in OPTIONAL
                if name in listed and has_table(results_dir, name)
            }
        )
        # tables written before a protocol was renamed read as today's names
        tables = {name: canonical_protocols(table) for name, table in tables.items()}
        bench = (
            with_unit_costs(read_table(results_dir, BENCH_SCORERS))
            if has_table(results_dir, BENCH_SCORERS)
            else None
        )
        studies = [read_failsafe_summary(path) for path in options.failsafe]
        advance(1)
        report = build_report(
            tables,
            run,
            max_timelines=options.max_timelines,
            bench_scorers=bench,
            failsafe=studies,
            comparisons=options.comparisons,
        )
        advance(1)
        html_path, md_path = out / "report.html", out / "report.md"
        try:
            figure_paths = _write_files(out, report, html_path, md_path)
        except BaseException:
            # half a report (figures without the page linking them) misleads: none at all
            remove_report(out)
            raise
        advance(1)
    return ReportResult(html_path, md_path, figure_paths, report.notes)


def _write_files(out: Path, report: Any, html_path: Path, md_path: Path) -> list[Path]:
    """The figures, then the two pages; returns the figures' paths."""
    from workbench.io.atomic import atomic_output
    from workbench.report.render import to_html, to_markdown

    figure_paths = []
    for name, png in report.figures().items():
        path = out / FIGURE_DIR / f"{name}.png"
        with atomic_output(path) as handle:
            handle.write(png)
        figure_paths.append(path)
    # the figures folder is the report's own: a figure of an earlier report that this one
    # does not draw (fewer timelines, another study) would be linked by nothing and mislead
    for stale in sorted(set((out / FIGURE_DIR).glob("*.png")) - set(figure_paths)):
        stale.unlink()
    with atomic_output(html_path, "w") as handle:
        handle.write(to_html(report))
    with atomic_output(md_path, "w") as handle:
        handle.write(to_markdown(report, FIGURE_DIR))
    return figure_paths
