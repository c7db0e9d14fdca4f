"""The timing of `workbench bench scorers` (:mod:`workbench.benchmarking`): cases interleaved in
rounds, by CPU time.

A shared machine's speed changes within seconds, so a case timed once, for a few calls, a minute
after another case, gives a ratio that does not reproduce. Here every case is built once, in one
process, and each round times every (case, batch size) in turn (the order rotated by one each
round): each for at least ``min_seconds`` and ``min_calls`` calls after its warm-up, then the
two roofline probes (a matrix product and a 64 MB copy, each for ``probe_seconds``) right after
it, so that every case has a bound of its own seconds in every round. The ratio of a round is
the case's time per frame over that bound; a case's row gives the median over rounds and the
spread (quartiles, min and max).

The clock is the process's CPU time by default (``time.process_time``, all threads): the work
other processes do does not count, though they still slow a case by sharing caches and memory
bandwidth, alike for the case and its probes. ``clock="wall"`` times wall seconds instead.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

if TYPE_CHECKING:
    from workbench.benchmarking import BenchScorersConfig, Probes
    from workbench.scoring.base import BenchCase

CLOCKS: dict[str, Callable[[], float]] = {"cpu": time.process_time, "wall": time.perf_counter}


def timed(work: Callable[[], Any], clock: Callable[[], float], seconds: float, calls: int) -> float:
    """Seconds per call of ``work``, called until both ``calls`` calls and ``seconds`` seconds
    of ``clock`` were spent (the mean over those calls)."""
    done, spent = 0, 0.0
    while done < calls or spent < seconds:
        start = clock()
        work()
        spent += clock() - start
        done += 1
    return spent / done


def probe_rates(probes: Probes, clock: Callable[[], float], seconds: float) -> tuple[float, float]:
    """(matmul GFLOP/s, copy GB/s) of the probes, each timed for ``seconds`` of ``clock``."""
    import torch

    n = probes.a.shape[0]
    matmul = timed(lambda: torch.mm(probes.a, probes.b, out=probes.product), clock, seconds, 1)
    copy = timed(lambda: probes.target.copy_(probes.source), clock, seconds, 1)
    moved = 2 * probes.source.numel() * probes.source.element_size()
    return 2 * n**3 / matmul / 1e9, moved / copy / 1e9


class _Subject:
    """One case built once: its scorer, FLOPs and bytes per frame, and a batch per size."""

    def __init__(self, case: BenchCase, config: BenchScorersConfig) -> None:
        from workbench.benchmarking import FRAME_SHAPE, build_case, layer_output_bytes

        self.case = case
        self.scorer = build_case(case, config.seed)
        self.flops = int(self.scorer.flops_per_frame())
        self.weights = int(self.scorer.model_bytes())
        rng = np.random.default_rng(config.seed)
        one = rng.integers(0, 256, (1, *FRAME_SHAPE), dtype=np.uint8)
        self.activations = one.nbytes + layer_output_bytes(self.scorer, one)
        self.frames = {
            b: rng.integers(0, 256, (b, *FRAME_SHAPE), dtype=np.uint8) for b in config.batch_sizes
        }

    def bytes_per_frame(self, batch: int) -> float:
        return self.weights / batch + self.activations  # the weights once per call

    def warm_up(self) -> None:
        for frames in self.frames.values():
            self.scorer.reset()
            self.scorer.score(frames)  # allocations, lazy initialisation


def interleaved_rounds(
    cases: Sequence[BenchCase], config: BenchScorersConfig, advance: Callable[[int], None]
) -> list[dict[str, Any]]:
    """Time every case at every batch size in ``config.rounds`` interleaved rounds; one row per
    (case, batch) with the median and spread of its ratio to the bound. ``advance(1)`` after each
    round."""
    import torch

    from workbench.benchmarking import Probes

    torch.set_num_threads(config.threads)
    clock = CLOCKS[config.clock]
    probes = Probes()
    samples: dict[tuple[str, int], list[tuple[float, float, float]]] = {}
    calls_per_round = max(1, math.ceil(config.min_calls / config.rounds))
    subjects: list[_Subject] = []
    for r in range(config.rounds):
        # every round builds its cases anew: a case built once kept, for all rounds of a run,
        # whatever speed its allocations happened to get (laplace at batch 64: 1.59 in two
        # runs on a quiet machine, 1.83 in every round of a third), so its rounds were one
        # sample; built per round, they are as many
        subjects = [_Subject(case, config) for case in cases]
        for subject in subjects:
            subject.warm_up()
        slots = [(s, b) for s in subjects for b in config.batch_sizes]
        shift = r % len(slots)
        for subject, batch in slots[shift:] + slots[:shift]:
            call = functools.partial(subject.scorer.score, subject.frames[batch])
            seconds = timed(call, clock, config.min_seconds, calls_per_round)
            gflops, gbs = probe_rates(probes, clock, config.probe_seconds)
            samples.setdefault((subject.case.name, batch), []).append(
                (seconds / batch * 1e3, gflops, gbs)
            )
        advance(1)
    return [  # the last round's builds say what a row reports besides its times
        _row(subject, batch, np.asarray(samples[subject.case.name, batch]), calls_per_round)
        for subject in subjects
        for batch in config.batch_sizes
    ]


def _row(subject: _Subject, batch: int, sample: np.ndarray, calls: int) -> dict[str, Any]:
    """The table row of one (case, batch): ``sample`` is (rounds, [ms/frame, GFLOP/s, GB/s])."""
    ms, gflops, gbs = sample[:, 0], sample[:, 1], sample[:, 2]
    moved = subject.bytes_per_frame(batch)
    ratios = ms / np.maximum(subject.flops / (gflops * 1e6), moved / (gbs * 1e6))
    flop_bound = subject.flops / (np.median(gflops) * 1e6)
    memory_bound = moved / (np.median(gbs) * 1e6)
    q25, q50, q75 = np.percentile(ratios, [25, 50, 75])
    return {
        "case": subject.case.name,
        "scorer": subject.scorer.name,
        "size": subject.case.size,
        "fused": subject.case.fused,
        "batch": batch,
        "ms_per_frame": float(np.median(ms)),
        "best_ms_per_frame": float(ms.min()),
        "rounds": len(ms),
        "calls": len(ms) * calls,
        "flop_per_frame": subject.flops,
        "bytes_per_frame": float(moved),
        "matmul_peak_gflops": float(np.median(gflops)),
        "memory_bandwidth_gbs": float(np.median(gbs)),
        "flop_bound_ms_per_frame": float(flop_bound),
        "memory_bound_ms_per_frame": float(memory_bound),
        "bound_ms_per_frame": float(max(flop_bound, memory_bound)),
        "binding": "memory" if memory_bound > flop_bound else "flop",
        "ratio_to_bound": float(q50),
        "ratio_q25": float(q25),
        "ratio_q75": float(q75),
        "ratio_min": float(ratios.min()),
        "ratio_max": float(ratios.max()),
        "model_mb": subject.weights / 1e6,
    }


def compare_runs(before: pl.DataFrame, after: pl.DataFrame, tolerance: float) -> pl.DataFrame:
    """Per (case, batch) of both tables: the two median ratios, ``change`` = after / before - 1
    and ``within`` = ``|change| <= tolerance`` (the reproducibility check of two runs)."""
    keys = ["case", "batch"]
    left = before.select(*keys, pl.col("ratio_to_bound").alias("ratio_before"))
    right = after.select(*keys, pl.col("ratio_to_bound").alias("ratio_after"))
    joined = left.join(right, on=keys, how="inner", maintain_order="left")
    change = pl.col("ratio_after") / pl.col("ratio_before") - 1
    return joined.with_columns(change.alias("change")).with_columns(
        (pl.col("change").abs() <= tolerance).alias("within")
    )


def case_memory(case: BenchCase, config: BenchScorersConfig) -> dict[str, float]:
    """Peak resident MB of building ``case`` and scoring one batch of every size (run in a fresh
    interpreter, so that the peak is this case's alone), and the MB before it was built."""
    import torch

    from workbench.benchmarking import _rss_mb

    torch.set_num_threads(config.threads)
    before = _rss_mb()
    _Subject(case, config).warm_up()
    return {"peak_rss_mb": _rss_mb(), "rss_before_mb": before}
