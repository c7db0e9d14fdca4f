"""The cost of fail-safe studies: the cost table, each monitor's verdict against the reference
triggers, and the cost curve as a PNG (``docs/failsafe.md``).

    .venv/bin/python scripts/failsafe_cost.py out/fs-*.json [--png docs/failsafe_cost.png]

Input: outputs of ``workbench study failsafe --json``, one per trigger and confidence level.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.io.atomic import atomic_output
from workbench.pipeline.report import read_failsafe_summary
from workbench.report.failsafe_cost import (
    COST_COLUMNS,
    cost_cells,
    cost_figure,
    verdicts,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="+", type=Path, help="JSON outputs of --json")
    parser.add_argument("--png", type=Path, help="write the cost curve here")
    args = parser.parse_args(argv)
    summaries = [read_failsafe_summary(path) for path in args.studies]
    print("| " + " | ".join(COST_COLUMNS) + " |")
    print("|" + "---|" * len(COST_COLUMNS))
    for summary in summaries:
        print("| " + " | ".join(cost_cells(summary)) + " |")
    print()
    for line in verdicts(summaries):
        print(f"- {line}")
    if args.png is not None:
        with atomic_output(args.png, "wb") as handle:
            handle.write(cost_figure(summaries))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
