"""The timing harness of ``workbench bench scorers`` (the paper's RQ4): the cost of a bench case
(:class:`workbench.scoring.base.BenchCase`), measured in this process or a fresh one.

The cases are those the registered scorers declare (:data:`workbench.scoring.REGISTRY`, each
entry's ``bench_cases``: DE 5/10/50 fused and as a loop over members, MC-Dropout S 32/64/128,
SelfOracle, ThirdEye). For each case and each batch size (1 = online monitoring, 64 = offline):
the median (and best) milliseconds per frame, preprocessing included; the peak resident memory
of a fresh process that only builds and runs that scorer; the model size.

Beside it, the roofline bound, measured in the same process: a case cannot be faster than its
FLOPs at the fp32 matrix-multiply rate (the FLOP bound), nor than the bytes it must move at the
memory bandwidth of a large copy (the memory bound: its weights once per call, so
weights / batch per frame, plus the camera frame and the output of every layer once). Its bound
is the larger of the two, and the table says which binds: SelfOracle at batch 1 reads 157 MB of
weights per frame, so memory binds there. The ratio is measured time / bound. The cases are
timed in interleaved rounds, by CPU time, with the bound probed beside every case in every round
(:mod:`workbench.benchmark_rounds`); the ratio is the median over rounds, with its spread. Models
are randomly initialised (the cost does not depend on the weights); frames are random 160x320
RGB images (the simulator's camera). The verb (run every case, write the table) is
:mod:`workbench.pipeline.bench`.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import polars as pl

from workbench.errors import ConfigError, ExternalToolError

if TYPE_CHECKING:
    from workbench.scoring.base import BenchCase

FRAME_SHAPE = (160, 320, 3)


@dataclass(frozen=True)
class BenchScorersConfig:
    """How the benchmark runs.

    Attributes:
        quick: small configurations, batch sizes 1 and 8, few repeats, in-process (CI, tests).
        batch_sizes: frames per call (1 = online, 64 = offline).
        min_calls: calls timed per case and batch size over all rounds (at least; spread evenly).
        min_seconds: in every round, keep timing a case until this much time was spent.
        rounds: interleaved rounds (each times every case and batch size once, then the probes).
        probe_seconds: time each roofline probe for this long beside every case and round.
        clock: ``cpu`` (the process's CPU time, all threads) or ``wall``.
        threads: torch CPU threads.
        isolate: one fresh process per case, so that peak memory is that case's alone.
        cases: what to measure (default: the full or the quick set).
        seed: seed of the random models and frames.
    """

    quick: bool = False
    batch_sizes: tuple[int, ...] = (1, 64)
    min_calls: int = 10
    min_seconds: float = 1.0
    rounds: int = 5
    probe_seconds: float = 0.2
    clock: str = "cpu"
    threads: int = 2
    isolate: bool = True
    cases: tuple[BenchCase, ...] = field(default=())
    seed: int = 0

    def __post_init__(self) -> None:
        sizes_ok = bool(self.batch_sizes) and min(self.batch_sizes) >= 1
        if min(self.min_calls, self.threads, self.rounds) < 1 or not sizes_ok:
            raise ConfigError("bench: min_calls, rounds, threads and batch sizes must be >= 1")
        if self.clock not in ("cpu", "wall"):
            raise ConfigError(f"bench: clock must be cpu or wall, got {self.clock!r}")

    @classmethod
    def quick_config(cls, threads: int = 1) -> BenchScorersConfig:
        return cls(
            quick=True,
            batch_sizes=(1, 8),
            min_calls=2,
            min_seconds=0.0,
            rounds=2,
            probe_seconds=0.0,
            threads=threads,
            isolate=False,
        )

    def selected_cases(self) -> tuple[BenchCase, ...]:
        """``cases``, or the unit of cost (``dave2``) and every registered scorer's quick or full
        cases."""
        from workbench.scoring.registry import registered_bench_cases

        return self.cases or (unit_case(), *registered_bench_cases(quick=self.quick))

    def only_cases(self, names: list[str]) -> tuple[BenchCase, ...]:
        """The selected cases named ``names`` (a name of no case is a :class:`ConfigError`)."""
        cases = self.selected_cases()
        unknown = sorted(set(names) - {c.name for c in cases})
        if unknown:
            known = ", ".join(c.name for c in cases)
            raise ConfigError(f"bench: no case {', '.join(unknown)} (cases: {known})")
        return tuple(c for c in cases if c.name in names)


COPY_MB = 64  # the bandwidth probe: a copy well beyond the 4 MB of L2 per core


class Probes:
    """The two rates of the roofline, each timed in one short operation after every call:
    fp32 matrix multiply (GFLOP/s) and memory copy (GB/s, bytes read + written)."""

    def __init__(self, matmul_n: int = 768, copy_mb: int = COPY_MB) -> None:
        import torch

        self.a, self.b = torch.randn(matmul_n, matmul_n), torch.randn(matmul_n, matmul_n)
        self.product = torch.empty(matmul_n, matmul_n)
        self.source = torch.ones(copy_mb * 2**20 // 4)
        self.target = torch.empty_like(self.source)
        self.target.copy_(self.source)  # touch every page before timing

    def matmul_gflops(self) -> float:
        import torch

        start = time.perf_counter()
        torch.mm(self.a, self.b, out=self.product)
        return 2 * self.a.shape[0] ** 3 / (time.perf_counter() - start) / 1e9

    def copy_gbs(self) -> float:
        start = time.perf_counter()
        self.target.copy_(self.source)
        moved = 2 * self.source.numel() * self.source.element_size()
        return moved / (time.perf_counter() - start) / 1e9


def layer_output_bytes(scorer: Any, frames: np.ndarray) -> int:
    """Bytes of the outputs of every layer with weights that one ``score(frames)`` computes.

    Counted with a global forward hook, so it needs nothing of the scorer; per frame it is the
    activation traffic a layer-by-layer computation cannot avoid (each output written once).
    A scorer whose networks run outside torch (onnxruntime) is counted on the same networks in
    torch, its ``torch_equivalent()``: the layers, and so their outputs, are the same."""
    import torch

    equivalent = getattr(scorer, "torch_equivalent", None)
    if equivalent is not None:
        scorer = equivalent()
    total = 0

    def count(module: Any, _inputs: Any, output: Any) -> None:
        nonlocal total
        if isinstance(output, torch.Tensor) and next(module.parameters(False), None) is not None:
            total += output.numel() * output.element_size()

    handle = torch.nn.modules.module.register_module_forward_hook(count)
    try:
        scorer.reset()
        scorer.score(frames)
    finally:
        handle.remove()
    return total


UNIT_CASE = "dave2"  # one DAVE-2 forward pass: what the single-pass cost targets are stated in


def unit_case() -> BenchCase:
    """The ``dave2`` row: one forward pass of one DAVE-2, preprocessing included (in full and
    quick sets); not a scorer, so not in the registry."""
    from workbench.scoring.base import BenchCase
    from workbench.scoring.single_pass import Dave2ForwardConfig

    return BenchCase(UNIT_CASE, Dave2ForwardConfig(), size=1, quick=True)


def build_case(case: BenchCase, seed: int) -> Any:
    """A scorer of ``case`` with randomly initialised models (seeded with ``seed``)."""
    import torch

    from workbench.scoring.registry import scorer_for_config
    from workbench.scoring.single_pass import Dave2Forward, Dave2ForwardConfig

    torch.manual_seed(seed)
    if isinstance(case.config, Dave2ForwardConfig):
        return Dave2Forward.with_random_weights(case.config)
    return scorer_for_config(case.config).random_scorer(case.config)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def measure_isolated(case: BenchCase, config: BenchScorersConfig) -> dict[str, float]:
    """:func:`~workbench.benchmark_rounds.case_memory` in a fresh interpreter
    (``python -m workbench.benchmarking``): the peak memory of that case alone."""
    import json
    import pickle
    import subprocess
    import sys

    request = pickle.dumps((case, config))
    done = subprocess.run(
        [sys.executable, "-m", "workbench.benchmarking"],
        input=request,
        capture_output=True,
        check=False,
    )
    if done.returncode != 0:
        error = done.stderr.decode(errors="replace").strip()[-2000:]
        raise ExternalToolError(f"bench case {case.name} failed: {error}")
    return json.loads(done.stdout.decode().strip().splitlines()[-1])


def fused_speedups(table: pl.DataFrame, cases: Sequence[BenchCase]) -> list[tuple[str, int, float]]:
    """(case, batch, baseline ms / case ms) for every case of ``cases`` measured beside its
    :attr:`~workbench.scoring.base.BenchCase.baseline` at the same batch, in the table's order
    (``de5`` and ``de5_fused`` beside ``de5_loop``)."""
    baseline = {case.name: case.baseline for case in cases if case.baseline is not None}
    ms = {(r["case"], r["batch"]): r["ms_per_frame"] for r in table.iter_rows(named=True)}
    speedups = []
    for (case, batch), value in ms.items():
        reference = (baseline.get(case), batch)
        if reference in ms and value > 0:
            speedups.append((case, batch, ms[reference] / value))
    return speedups


def unit_ratios(table: pl.DataFrame) -> dict[tuple[str, int], float]:
    """(case, batch) -> its cost over the ``dave2`` row's at the same batch (same run).

    The machine's speed drifts between cases, so a cost is not the raw ms/frame but the case's
    ratio to its bound (each call against rates probed right after it) times its bound at the
    run's median rates: what the case would take on one machine speed."""
    if table.is_empty():
        return {}
    # a median of a non-empty float column is a float (polars types it as any literal)
    flop_rate = float(cast(float, table["matmul_peak_gflops"].median())) * 1e9
    byte_rate = float(cast(float, table["memory_bandwidth_gbs"].median())) * 1e9
    cost = {
        (r["case"], r["batch"]): r["ratio_to_bound"]
        * max(r["flop_per_frame"] / flop_rate, r["bytes_per_frame"] / byte_rate)
        for r in table.iter_rows(named=True)
    }
    return {
        (case, batch): value / cost[UNIT_CASE, batch]
        for (case, batch), value in cost.items()
        if cost.get((UNIT_CASE, batch), 0) > 0
    }


UNIT_COST_COLUMNS = (
    "case", "batch", "ratio_to_bound", "flop_per_frame", "bytes_per_frame",
    "matmul_peak_gflops", "memory_bandwidth_gbs",
)  # fmt: skip


def with_unit_costs(table: pl.DataFrame) -> pl.DataFrame:
    """``table`` with an ``x_dave2`` column (:func:`unit_ratios`; null where its batch has no
    ``dave2`` row), for the report; a table without those columns comes back as it was."""
    if not set(UNIT_COST_COLUMNS) <= set(table.columns):
        return table
    ratios = unit_ratios(table)
    values = [ratios.get((r["case"], r["batch"])) for r in table.iter_rows(named=True)]
    return table.with_columns(pl.Series("x_dave2", values, dtype=pl.Float64))


def _main() -> None:
    """Child side of :func:`measure_isolated`: a pickled (case, config) on stdin, the memory
    figures as JSON."""
    import json
    import pickle
    import sys

    from workbench.benchmark_rounds import case_memory

    case, config = pickle.loads(sys.stdin.buffer.read())
    print(json.dumps(case_memory(case, config)))


if __name__ == "__main__":
    _main()
