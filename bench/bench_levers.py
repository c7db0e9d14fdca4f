"""DE5's execution levers against its roofline bound, by CPU time, interleaved rounds.

    .venv/bin/python bench/bench_levers.py [--batch 64] [--rounds 5] [--threads 1] [--seconds 1]

The variants run the same five random-weight DAVE-2 members on the same preprocessed frames
(preprocessing, the same for all, is timed once and reported apart): the loop over members
(NCHW and channels-last, eager, as the scorer runs beyond one frame), the fused network (conv1
of all members as one convolution, grouped convolutions after it; channels-last), each of those
under ``torch.compile`` (inductor, CPU), and each exported to ONNX and run by onnxruntime
(the loop as ``deep_ensemble:engine=onnxruntime`` runs it, its threads following torch's). Every
variant's predictions are compared with the eager fp32 loop's (largest relative difference);
a round times every variant in turn (rotated) for ``--seconds`` and at least 2 calls, each with
the matmul probe of :mod:`workbench.benchmark_rounds` right after it, and a variant's ratio
is the median over rounds of its CPU time over 5 DAVE-2 passes' FLOPs at the probed rate.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def variants(members, x, compile_too):
    import torch

    from workbench.scoring.deep_ensemble import FusedDave2Ensemble, MemberLoop
    from workbench.scoring.onnx_ensemble import OnnxRuntimeNetwork

    nchw = MemberLoop(members).eval()
    ort_loop = OnnxRuntimeNetwork(nchw)  # the scorer's engine=onnxruntime
    # copies: Module.to converts in place, which would leave the NCHW loop channels-last
    cl = MemberLoop([copy.deepcopy(m).to(memory_format=torch.channels_last) for m in members])
    fused = FusedDave2Ensemble(list(cl.members)).eval().to(memory_format=torch.channels_last)
    xc = x.contiguous(memory_format=torch.channels_last)
    out = {
        "loop_nchw": lambda: nchw(x),
        "loop_cl": lambda: cl(xc),
        "fused_cl": lambda: fused(xc),
        "ort_loop": lambda: ort_loop(x),
        "ort_fused": (lambda f: lambda: f(x))(OnnxRuntimeNetwork(fused)),
    }
    if compile_too:
        compiled_loop = torch.compile(cl, dynamic=False)
        compiled_fused = torch.compile(fused, dynamic=False)
        out["compile_loop"] = lambda: compiled_loop(xc)
        out["compile_fused"] = lambda: compiled_fused(xc)
    return out


def main() -> None:
    import torch

    from workbench.benchmark_rounds import probe_rates, timed
    from workbench.benchmarking import FRAME_SHAPE, Probes
    from workbench.models.dave2 import Dave2
    from workbench.models.preprocessing import preprocess_batch
    from workbench.scoring.cost import dave2_flops
    from workbench.scoring.deep_ensemble import MemberLoop

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--no-compile", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    members = [Dave2().eval().requires_grad_(False) for _ in range(5)]
    frames = np.random.default_rng(0).integers(0, 256, (args.batch, *FRAME_SHAPE), dtype=np.uint8)
    clock = time.process_time
    prep = timed(lambda: preprocess_batch(frames), clock, args.seconds, 2) / args.batch * 1e3
    x = preprocess_batch(frames)
    with torch.inference_mode():
        reference = MemberLoop(members).eval()(x).double().numpy()
    started = time.perf_counter()
    runs = variants(members, x, not args.no_compile)
    scale = np.abs(reference).max()
    with torch.inference_mode():
        differences = {}
        for name, run in runs.items():
            y = run()  # warm-up (compilation, allocations)
            y = y.double().numpy() if hasattr(y, "double") else np.asarray(y, np.float64)
            differences[name] = float(np.abs(y - reference).max() / scale)
        print(f"setup and compilation {time.perf_counter() - started:.0f} s wall")
        flops = 5 * dave2_flops()
        probes, names = Probes(), list(runs)
        ratios = {name: [] for name in names}
        ms = {name: [] for name in names}
        for r in range(args.rounds):
            for name in names[r % len(names) :] + names[: r % len(names)]:
                seconds = timed(runs[name], clock, args.seconds, 2)
                gflops, _ = probe_rates(probes, clock, 0.2)
                ms[name].append(seconds / args.batch * 1e3)
                ratios[name].append(ms[name][-1] / (flops / (gflops * 1e6)))
    print(
        f"DE5 network at batch {args.batch}, {args.threads} thread(s), {args.rounds} rounds, CPU"
        f" time; preprocessing {prep:.2f} ms/frame apart; bound = 5 x {dave2_flops() / 1e6:.1f}"
        " MFLOP at the probed matmul rate"
    )
    print(f"{'variant':14s} {'ms/frame':>8s} {'ratio':>6s} {'IQR':>11s} {'max rel diff':>12s}")
    for name in names:
        q25, q50, q75 = np.percentile(ratios[name], [25, 50, 75])
        print(
            f"{name:14s} {np.median(ms[name]):8.2f} {q50:6.2f} {q25:5.2f}-{q75:5.2f}"
            f" {differences[name]:12.1e}"
        )


if __name__ == "__main__":
    main()
