"""The single-pass predictors' cost over one DAVE-2 pass, by CPU time, cases interleaved.

    .venv/bin/python bench/bench_single_pass.py [--rounds 15] [--batch 64] [--out FILE.json]

`workbench bench scorers` times each case in its own process, one after the other, and corrects
for the machine's speed with probes; on a shared machine whose load changes within seconds the
probes themselves are noisy and a case's "x dave2" can move by 2-3x between runs. Here every
round scores one batch with each case in turn (the order rotated each round), on one torch
thread, and measures the process's CPU time: work that others' processes do not add to, though
they still slow it by sharing caches and memory bandwidth, alike for cases timed a second
apart. The ratio of a case is the median over rounds of its CPU time over the ``dave2`` pass's
of the same round (with the 25th and 75th percentiles). The cases and their random-weight
models are those of `bench scorers` (the registry's bench cases; ``feature_knn`` and
``feature_mahalanobis`` with 10,000 reference frames).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = ("dave2", "de5", "laplace", "feature_knn", "feature_mahalanobis", "metamorphic")


def main() -> None:
    import torch

    from workbench.benchmarking import FRAME_SHAPE, BenchScorersConfig, build_case
    from workbench.io.atomic import atomic_output

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cases = BenchScorersConfig().only_cases(list(CASES))
    scorers = {case.name: build_case(case, seed=0) for case in cases}
    frames = np.random.default_rng(0).integers(0, 256, (args.batch, *FRAME_SHAPE), dtype=np.uint8)
    for scorer in scorers.values():  # warm-up: allocations, lazy initialisation
        scorer.reset()
        scorer.score(frames)
    cpu = {name: [] for name in scorers}
    names = list(scorers)
    for r in range(args.rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            start = time.process_time()
            scorers[name].score(frames)
            cpu[name].append((time.process_time() - start) / args.batch * 1e3)
    unit = np.asarray(cpu["dave2"])
    rows = {}
    print(f"batch {args.batch}, 1 thread, {args.rounds} rounds; CPU ms/frame and x dave2")
    for name, times in cpu.items():
        ratio = np.asarray(times) / unit
        q25, q50, q75 = np.percentile(ratio, [25, 50, 75])
        rows[name] = {"cpu_ms_per_frame": float(np.median(times)), "x_dave2": float(q50)}
        rows[name].update(x_dave2_q25=float(q25), x_dave2_q75=float(q75))
        print(f"{name:20s} {np.median(times):7.2f} ms  x dave2 {q50:5.2f} [{q25:.2f}, {q75:.2f}]")
    if args.out is not None:
        with atomic_output(args.out, "w") as f:
            f.write(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
