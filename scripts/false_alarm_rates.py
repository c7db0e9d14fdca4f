"""Measured false-alarm rate of every calibrated threshold on held-out nominal runs, next to alpha.

    .venv/bin/python scripts/false_alarm_rates.py RESULTS_DIR BASELINE_DIR [--scorer de5]

RESULTS_DIR is a `workbench evaluate` folder (its thresholds table: both methods, every
confidence); BASELINE_DIR the baseline arm of a `workbench study failsafe` (its per-run records
hold the watched score traces). A nominal run is held out when its name is not among the
threshold's calibration simulations; a false alarm is a one-second window maximum above the
threshold (workbench.monitoring.failsafe_metrics.false_alarm_windows).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from workbench.evaluation.calibration import METHODS
from workbench.io.tables import load_thresholds
from workbench.monitoring.failsafe_metrics import false_alarm_windows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("baseline", type=Path)
    parser.add_argument("--scorer", default="de5")
    parser.add_argument("--prefix", default="heldout", help="held-out nominal run names")
    args = parser.parse_args(argv)
    table = load_thresholds(args.results)
    table = table.filter(table["scorer"] == args.scorer)
    records = {
        path.stem: json.loads(path.read_text())
        for path in sorted(args.baseline.glob(f"{args.prefix}*.json"))
    }
    print("method     confidence  alpha    threshold  windows  false alarms  rate")
    for row in table.sort("confidence").iter_rows(named=True):
        calibrated = set(row.get("nominal_simulations") or [])
        held_out = {n: r for n, r in records.items() if n not in calibrated}
        for method, column in METHODS.items():
            threshold = row.get(column)
            if threshold is None or not math.isfinite(threshold):
                print(f"{method:<10} {row['confidence']:<11} {1 - row['confidence']:<8.5f} "
                      "undefined (too few calibration windows)")  # fmt: skip
                continue
            counts = [
                false_alarm_windows(np.array(r["t_ns"]), np.array(r["score"]), threshold)
                for r in held_out.values()
            ]
            windows, alarms = sum(c[0] for c in counts), sum(c[1] for c in counts)
            print(
                f"{method:<10} {row['confidence']:<11} {1 - row['confidence']:<8.5f} "
                f"{threshold:<10.6f} {windows:<8} {alarms:<13} {alarms / max(windows, 1):.4f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
