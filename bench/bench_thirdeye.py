"""ThirdEye's layout: rows per forward/backward pass and conv1's input gradient, in one run.

    .venv/bin/python bench/bench_thirdeye.py [--batch 64] [--rounds 5] [--threads 1]
        [--baseline OLD_THIRDEYE.py]

Times ``ThirdEyeScorer.score`` on a batch of random 160x320 frames (random DAVE-2 weights, 20
noisy copies) for several ``max_rows`` (noisy copies per pass; 0 = the whole batch in one pass)
and with conv1's input gradient taken by autograd instead of the space-to-depth form. The
variants run interleaved, round after round, so that a drift of the shared machine's speed hits
them alike; printed per variant: the process CPU time and the wall time per frame, minimum and
median over rounds, and the ratio of the minima to the default configuration. On a machine
shared with other busy processes, CPU time is the steadier measure (wall time includes waiting
for a core). ``--baseline FILE`` also times another version of ``workbench/scoring/thirdeye.py``
(e.g. ``git show c405207:workbench/scoring/thirdeye.py > /tmp/thirdeye_main.py``) with its own
default configuration.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch

from workbench.models.dave2 import Dave2
from workbench.scoring.thirdeye import ThirdEyeConfig, ThirdEyeScorer

DEFAULT = f"max_rows={ThirdEyeConfig().max_rows} (default)"


def with_autograd_conv1(scorer: ThirdEyeScorer, model: Dave2) -> ThirdEyeScorer:
    """``scorer`` with conv1 back to a plain (channels-last) convolution."""
    conv1 = torch.nn.Conv2d(3, 24, 5, stride=2)
    conv1.load_state_dict(model.conv1.state_dict())
    scorer.model.conv1 = conv1.requires_grad_(False).to(memory_format=torch.channels_last)
    return scorer


def variants(model: Dave2, baseline: Path | None) -> dict[str, object]:
    out: dict[str, object] = {}
    for rows in (20, 40, 80, 160, 0):
        name = DEFAULT if rows == ThirdEyeConfig().max_rows else f"max_rows={rows}"
        out[name] = ThirdEyeScorer(ThirdEyeConfig(max_rows=rows), model)
    out["default, conv1 by autograd"] = with_autograd_conv1(
        ThirdEyeScorer(ThirdEyeConfig(), model), model
    )
    if baseline is not None:
        spec = importlib.util.spec_from_file_location("thirdeye_baseline", baseline)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up
        spec.loader.exec_module(module)
        out[f"baseline {baseline.name}"] = module.ThirdEyeScorer(module.ThirdEyeConfig(), model)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--baseline", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = Dave2()
    scorers = variants(model, args.baseline)
    frames = np.random.default_rng(0).integers(0, 256, (args.batch, 160, 320, 3), dtype=np.uint8)
    for scorer in scorers.values():
        scorer.score(frames[:2])  # warm-up
    cpu: dict[str, list[float]] = {name: [] for name in scorers}
    wall: dict[str, list[float]] = {name: [] for name in scorers}
    for _ in range(args.rounds):
        for name, scorer in scorers.items():
            scorer.reset()
            cpu_start, wall_start = time.process_time(), time.perf_counter()
            scorer.score(frames)
            cpu[name].append((time.process_time() - cpu_start) / args.batch * 1e3)
            wall[name].append((time.perf_counter() - wall_start) / args.batch * 1e3)
    print(
        f"ThirdEye, batch {args.batch}, {args.threads} thread(s), {args.rounds} interleaved "
        "rounds; ms per frame (20 noisy copies)"
    )
    print(f"{'variant':34s} {'CPU min':>8s} {'median':>8s} {'vs default':>10s} {'wall min':>9s}")
    for name in scorers:
        print(
            f"{name:34s} {min(cpu[name]):8.1f} {statistics.median(cpu[name]):8.1f} "
            f"{min(cpu[name]) / min(cpu[DEFAULT]):10.2f} {min(wall[name]):9.1f}"
        )


if __name__ == "__main__":
    main()
