"""A Markdown table of `workbench study failsafe --json` outputs, one row per study.

    .venv/bin/python scripts/failsafe_table.py out/fs-*.json

Columns: mode (and fallback), calibration method and confidence, failures without and with,
prevented (fraction), caused, nominal interventions and per km, autonomy ratios, stranded runs,
lead time p10/p50/p90 (unwarned), time to safe p50/max, false-alarm rate on held-out nominal
windows against alpha.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.pipeline.report import read_failsafe_summary
from workbench.report.sections import FAILSAFE_COLUMNS, failsafe_cells


def row(summary: dict) -> str:
    """One study's line."""
    return "| " + " | ".join(failsafe_cells(summary)) + " |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="+", type=Path, help="JSON outputs of --json")
    args = parser.parse_args(argv)
    print("| " + " | ".join(FAILSAFE_COLUMNS) + " |")
    print("|" + "---|" * len(FAILSAFE_COLUMNS))
    for path in args.studies:
        print(row(read_failsafe_summary(path)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
