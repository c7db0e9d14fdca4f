"""How much of `workbench score` is reading and decoding the camera JPEGs, by CPU time.

    .venv/bin/python bench/bench_decode.py [LOG.mcap ...] [--scorer SPEC ...] [--batch 64]

Per log: the CPU seconds of reading the camera messages (protobuf, no decode), of decoding them
(``CameraBatch.decode``) and of each scorer's ``score`` on the decoded frames, one torch thread;
the share of decoding in a ``score`` call that decodes once per scorer (as ``run_scorer`` did
before the decode was shared) and in one that decodes once for all scorers. Frames per CPU
second per stage are printed beside it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    import torch

    from workbench.io import channels
    from workbench.io.log_reader import LogReader
    from workbench.scoring import parse_scorer_spec

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "logs", nargs="*", type=Path, default=sorted(ROOT.glob("sample_logs/*.mcap"))
    )
    parser.add_argument("--scorer", action="append", default=None)
    parser.add_argument("--batch", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(1)
    specs = [
        parse_scorer_spec(s)
        for s in args.scorer
        or ["deep_ensemble:members=2,label=de2", "mc_dropout:samples=4,label=mcd4"]
    ]
    scorers = {spec.label: spec.build(None) for spec in specs}
    total = {"read": 0.0, "decode": 0.0, **{label: 0.0 for label in scorers}}
    frames_seen = 0
    for log_path in args.logs:
        with LogReader(log_path) as log:
            start = time.process_time()
            batches = list(log.iter_camera(batch_size=args.batch))
            total["read"] += time.process_time() - start
        for scorer in scorers.values():
            scorer.reset()
        for batch in batches:
            start = time.process_time()
            frames = batch.decode(f"{log_path}: {channels.CAMERA}")
            total["decode"] += time.process_time() - start
            frames_seen += len(frames)
            for label, scorer in scorers.items():
                start = time.process_time()
                scorer.score(frames)
                total[label] += time.process_time() - start
    scoring = sum(total[label] for label in scorers)
    per_scorer = len(scorers) * (total["read"] + total["decode"]) + scoring
    once = total["read"] + total["decode"] + scoring
    print(f"{len(args.logs)} logs, {frames_seen} frames, batch {args.batch}, 1 thread (CPU s)")
    for stage, seconds in total.items():
        print(f"{stage:10s} {seconds:7.2f} s  {frames_seen / seconds:8.0f} frames/s")
    share = (total["read"] + total["decode"]) * len(scorers) / per_scorer
    print(f"read+decode per scorer: {per_scorer:.2f} s, {share:.0%} of it reading/decoding")
    share = (total["read"] + total["decode"]) / once
    print(f"read+decode once:       {once:.2f} s, {share:.0%} of it reading/decoding")


if __name__ == "__main__":
    main()
