"""What ``deep_ensemble:engine=onnxruntime`` costs before its first score: build and first call.

    .venv/bin/python bench/bench_engine_start.py [--members 5,10,50] [--threads 1]

For each ensemble size (random-weight DAVE-2 members), in one process and in this order:
the wall and CPU seconds to build the scorer with the torch engine and with onnxruntime (which
exports the members' loop to ONNX in memory; the first export of a process includes the
exporter's start-up), then the wall seconds of onnxruntime's first call on one frame (which
makes the session) and of its second.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    import numpy as np
    import torch

    from workbench.models.dave2 import Dave2
    from workbench.scoring.deep_ensemble import DeepEnsembleConfig, DeepEnsembleScorer

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", default="5,10,50")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    frame = np.zeros((1, 160, 320, 3), np.uint8)
    for n in (int(k) for k in args.members.split(",")):
        members = [Dave2() for _ in range(n)]
        for engine in ("torch", "onnxruntime"):
            wall, cpu = time.perf_counter(), time.process_time()
            scorer = DeepEnsembleScorer(DeepEnsembleConfig(engine=engine), members)
            print(
                f"DE{n} {engine:11s} build {time.perf_counter() - wall:6.2f} s wall"
                f" {time.process_time() - cpu:6.2f} s CPU",
                flush=True,
            )
        for call in ("first", "second"):
            wall = time.perf_counter()
            scorer.score(frame)
            print(f"DE{n} onnxruntime {call} call {time.perf_counter() - wall:.3f} s wall")


if __name__ == "__main__":
    main()
