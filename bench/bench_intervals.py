"""Time the whole of ``workbench evaluate`` with and without the bootstrap intervals.

Usage: .venv/bin/python bench/bench_intervals.py LOG.mcap ... [--repeat N] [--bootstrap N]

Runs ``evaluate_logs`` (reading the logs, every table, writing the results folder) on the same
logs ``--repeat`` times each way, interleaved (off, on, off, on, ...; the order flips every
repeat), and prints every time, the medians and their ratio, from this one run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from workbench.evaluation import EvaluationConfig
from workbench.evaluation.uncertainty import BootstrapConfig
from workbench.pipeline.evaluate import EvaluateOptions, evaluate_logs


def _time(logs: list[Path], out: Path, n: int) -> float:
    options = EvaluateOptions(bootstrap=BootstrapConfig(n=n))
    started = time.perf_counter()
    evaluate_logs(logs, out, EvaluationConfig(), options)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("logs", nargs="+", type=Path)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--bootstrap", type=int, default=1000)
    args = parser.parse_args()
    times: dict[int, list[float]] = {0: [], args.bootstrap: []}
    with tempfile.TemporaryDirectory() as tmp:
        _time(args.logs, Path(tmp) / "warm", 0)  # imports and caches, not counted
        for i in range(args.repeat):
            order = (0, args.bootstrap) if i % 2 == 0 else (args.bootstrap, 0)
            for n in order:
                times[n].append(_time(args.logs, Path(tmp) / f"r{i}-{n}", n))
    for n, values in times.items():
        label = "without intervals" if n == 0 else f"with intervals (--bootstrap {n})"
        listed = ", ".join(f"{v:.2f}" for v in values)
        print(f"{label}: median {statistics.median(values):.2f} s ({listed})")
    ratio = statistics.median(times[args.bootstrap]) / statistics.median(times[0])
    print(f"ratio with / without: {ratio:.2f}")


if __name__ == "__main__":
    main()
