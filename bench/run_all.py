"""Run every benchmark of the project in turn (``make bench``); each prints its own figures.

    .venv/bin/python bench/run_all.py [--quick]

``--quick`` gives each benchmark a small input so the whole takes a couple of minutes; the
figures in the README and docs/ come from the full runs (each script's own defaults).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# (script, arguments of a quick run); the scorer benchmark is `workbench bench scorers`.
BENCHMARKS = [
    ("bench_ingest.py", ["--frames", "500", "--repeats", "2"]),
    ("bench_sim.py", ["--frames", "100"]),
    ("bench_train.py", ["--batches", "3"]),
    ("bench_scorers.py", ["--quick"]),
    ("bench_thirdeye.py", ["--batch", "8", "--rounds", "1"]),
    ("bench_ensemble.py", ["--batches", "1,64", "--rounds", "2"]),
    ("bench_levers.py", ["--batch", "8", "--rounds", "1", "--seconds", "0", "--no-compile"]),
    ("bench_engine_start.py", ["--members", "5"]),
    ("bench_decode.py", ["--scorer", "deep_ensemble:members=2,label=de2"]),
    ("bench_evaluation.py", ["--repeat", "1"]),
    ("bench_replicate.py", ["--repeat", "1"]),
    ("bench_view.py", ["--frames", "300"]),
]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small inputs")
    args = parser.parse_args()
    failed = []
    for script, quick in BENCHMARKS:
        command = [sys.executable, str(HERE / script), *(quick if args.quick else [])]
        print(f"\n=== {script} {' '.join(command[2:])}", flush=True)
        started = time.perf_counter()
        if subprocess.run(command, check=False).returncode != 0:
            failed.append(script)
        print(f"=== {script}: {time.perf_counter() - started:.0f} s", flush=True)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
