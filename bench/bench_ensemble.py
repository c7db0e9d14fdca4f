"""Deep ensembles: the fused network against the loop over members, interleaved in one run.

    .venv/bin/python bench/bench_ensemble.py [--members 5] [--batches 1,2,4,8,64] [--rounds 8]
        [--threads 1]

Times ``DeepEnsembleScorer.predictions`` on random 160x320 frames (random DAVE-2 weights) for
three configurations: every chunk fused (``fused_max_frames=0``), the loop over members
(``fused=0``) and the default (fused for chunks of at most ``fused_max_frames`` frames). The
variants run interleaved, round after round, so that a drift of the shared machine's speed hits
them alike; printed per batch size: the best ms per frame of each and the loop's time over the
fused network's (above 1: fused is faster). This is the measurement behind the default of
``fused_max_frames`` (docs/scoring.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch

from workbench.scoring.deep_ensemble import DeepEnsembleConfig, DeepEnsembleScorer


def variants(members: int) -> dict[str, DeepEnsembleScorer]:
    """The three configurations, sharing one set of random member weights."""
    torch.manual_seed(0)
    base = DeepEnsembleScorer.with_random_weights(DeepEnsembleConfig(members=members))
    configs = {
        "fused": DeepEnsembleConfig(members=members, fused_max_frames=0),
        "loop": DeepEnsembleConfig(members=members, fused=False),
        "default": DeepEnsembleConfig(members=members),
    }
    return {name: DeepEnsembleScorer(config, base.members) for name, config in configs.items()}


def time_batch(scorers: dict[str, DeepEnsembleScorer], batch: int, rounds: int) -> dict:
    """Best ms per frame of each scorer on ``batch`` frames, interleaved over ``rounds``."""
    frames = np.random.default_rng(0).integers(0, 256, (batch, 160, 320, 3), dtype=np.uint8)
    reference = scorers["loop"].predictions(frames)
    for scorer in scorers.values():  # same numbers, and a warm-up call
        np.testing.assert_allclose(scorer.predictions(frames), reference, atol=1e-6)
    calls = max(2, 64 // batch)
    best = {name: float("inf") for name in scorers}
    for _ in range(rounds):
        for name, scorer in scorers.items():
            started = time.perf_counter()
            for _ in range(calls):
                scorer.predictions(frames)
            per_frame = (time.perf_counter() - started) / calls / batch * 1e3
            best[name] = min(best[name], per_frame)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=5)
    parser.add_argument("--batches", default="1,2,4,8,64")
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    scorers = variants(args.members)
    print(
        f"DE{args.members}, {args.threads} thread(s), {args.rounds} interleaved rounds; "
        "best ms per frame"
    )
    print(f"{'batch':>5}  {'fused':>8}  {'loop':>8}  {'default':>8}  loop/fused")
    for batch in (int(b) for b in args.batches.split(",")):
        best = time_batch(scorers, batch, args.rounds)
        print(
            f"{batch:5d}  {best['fused']:8.2f}  {best['loop']:8.2f}  {best['default']:8.2f}  "
            f"{best['loop'] / best['fused']:10.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
