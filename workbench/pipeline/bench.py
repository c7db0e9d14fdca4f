"""`workbench bench scorers`: the cost of every scorer (the paper's RQ4), measured in one run.

The cases are those the registered scorers declare (:data:`workbench.scoring.REGISTRY`, each
entry's ``bench_cases``: DE 5/10/50 fused and as a loop over members, MC-Dropout S 32/64/128,
SelfOracle, ThirdEye). For each case and each batch size (1 = online monitoring, 64 = offline):
the median (and best) milliseconds per frame, preprocessing included; the peak resident memory
of a fresh process that only builds and runs that scorer; the model size. Beside it, measured in
the same process: the fp32 matrix-multiply rate, the scorer's FLOPs per frame (convolutions and
dense layers only), the lower bound they imply (FLOPs / rate) and the ratio measured / bound.
The machine is shared and its speed drifts, so every timed call is paired with a matrix product
timed right after it, and the ratio is the median over calls. Models are randomly initialised
(the cost does not depend on the weights); frames are random 160x320 RGB images (the
simulator's camera).
"""

from __future__ import annotations

import platform
import resource
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench import __version__
from workbench.errors import ConfigError, ExternalToolError
from workbench.io.atomic import atomic_path

if TYPE_CHECKING:
    from workbench.scoring.base import BenchCase

FRAME_SHAPE = (160, 320, 3)


@dataclass(frozen=True)
class BenchScorersConfig:
    """How the benchmark runs.

    Attributes:
        quick: small configurations, batch sizes 1 and 8, few repeats, in-process (CI, tests).
        batch_sizes: frames per call (1 = online, 64 = offline).
        min_calls: calls timed per case and batch size (at least).
        min_seconds: keep timing until this much time was spent (batch 1 needs many calls).
        threads: torch CPU threads.
        isolate: one fresh process per case, so that peak memory is that case's alone.
        cases: what to measure (default: the full or the quick set).
        seed: seed of the random models and frames.
    """

    quick: bool = False
    batch_sizes: tuple[int, ...] = (1, 64)
    min_calls: int = 3
    min_seconds: float = 1.0
    threads: int = 2
    isolate: bool = True
    cases: tuple[BenchCase, ...] = field(default=())
    seed: int = 0

    def __post_init__(self) -> None:
        sizes_ok = bool(self.batch_sizes) and min(self.batch_sizes) >= 1
        if self.min_calls < 1 or self.threads < 1 or not sizes_ok:
            raise ConfigError("bench: min_calls, threads and batch sizes must be >= 1")

    @classmethod
    def quick_config(cls, threads: int = 1) -> BenchScorersConfig:
        return cls(
            quick=True,
            batch_sizes=(1, 8),
            min_calls=2,
            min_seconds=0.0,
            threads=threads,
            isolate=False,
        )

    def selected_cases(self) -> tuple[BenchCase, ...]:
        """``cases``, or every registered scorer's quick or full cases."""
        from workbench.scoring.registry import registered_bench_cases

        return self.cases or registered_bench_cases(quick=self.quick)


def matmul_peak_gflops(n: int = 1024, repeats: int = 10) -> float:
    """Best fp32 matrix-multiply rate (GFLOP/s) of ``n x n`` products with the current threads."""
    import torch

    a = torch.randn(n, n)
    b = torch.randn(n, n)
    out = torch.empty(n, n)
    torch.mm(a, b, out=out)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        torch.mm(a, b, out=out)
        best = min(best, time.perf_counter() - start)
    return 2 * n**3 / best / 1e9


def build_case(case: BenchCase, seed: int) -> Any:
    """A scorer of ``case`` with randomly initialised models (seeded with ``seed``)."""
    import torch

    from workbench.scoring.registry import scorer_for_config

    torch.manual_seed(seed)
    return scorer_for_config(case.config).random_scorer(case.config)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _matmul_gflops(a: Any, b: Any, out: Any) -> float:
    import torch

    start = time.perf_counter()
    torch.mm(a, b, out=out)
    return 2 * a.shape[0] ** 3 / (time.perf_counter() - start) / 1e9


def measure_case(case: BenchCase, config: BenchScorersConfig) -> list[dict[str, Any]]:
    """Time one case at every batch size; one row per batch size.

    The machine is shared, so its speed drifts: every timed call of the scorer is paired with a
    768x768 fp32 matrix product timed right after it, and the ratio to the FLOP bound is the
    median over calls of (call time) / (FLOPs / the paired matmul rate).
    """
    import torch

    torch.set_num_threads(config.threads)
    rss_start = _rss_mb()
    peak_before = matmul_peak_gflops()
    scorer = build_case(case, config.seed)
    flops = int(scorer.flops_per_frame())
    rng = np.random.default_rng(config.seed)
    n = 768
    a, b, product = torch.randn(n, n), torch.randn(n, n), torch.empty(n, n)
    rows = []
    for batch in config.batch_sizes:
        frames = rng.integers(0, 256, (batch, *FRAME_SHAPE), dtype=np.uint8)
        scorer.reset()
        scorer.score(frames)  # warm-up (allocations, lazy initialisation)
        times: list[float] = []
        peaks: list[float] = []
        spent = 0.0
        while len(times) < config.min_calls or spent < config.min_seconds:
            start = time.perf_counter()
            scorer.score(frames)
            elapsed = time.perf_counter() - start
            peaks.append(_matmul_gflops(a, b, product))
            times.append(elapsed / batch * 1e3)
            spent += elapsed
        ms = np.asarray(times)
        gflops = np.asarray(peaks)
        bounds = flops / (gflops * 1e9) * 1e3
        rows.append(
            {
                "case": case.name,
                "scorer": scorer.name,
                "size": case.size,
                "fused": case.fused,
                "batch": batch,
                "ms_per_frame": float(np.median(ms)),
                "best_ms_per_frame": float(ms.min()),
                "calls": len(times),
                "flop_per_frame": flops,
                "matmul_peak_gflops": float(np.median(gflops)),
                "matmul_peak_before_gflops": peak_before,
                "bound_ms_per_frame": float(flops / (np.median(gflops) * 1e9) * 1e3),
                "ratio_to_bound": float(np.median(ms / bounds)),
                "model_mb": scorer.model_bytes() / 1e6,
            }
        )
    rss_peak = _rss_mb()
    for row in rows:
        row["peak_rss_mb"] = rss_peak
        row["rss_before_mb"] = rss_start
    return rows


def _isolated(case: BenchCase, config: BenchScorersConfig) -> list[dict[str, Any]]:
    """``measure_case`` in a fresh interpreter (``python -m workbench.pipeline.bench``)."""
    import json
    import pickle
    import subprocess
    import sys

    request = pickle.dumps((case, config))
    done = subprocess.run(
        [sys.executable, "-m", "workbench.pipeline.bench"],
        input=request,
        capture_output=True,
        check=False,
    )
    if done.returncode != 0:
        error = done.stderr.decode(errors="replace").strip()[-2000:]
        raise ExternalToolError(f"bench case {case.name} failed: {error}")
    return json.loads(done.stdout.decode().strip().splitlines()[-1])


def bench_scorers(
    config: BenchScorersConfig, out_dir: str | Path, *, quiet: bool = True
) -> pl.DataFrame:
    """Run the benchmark and write ``OUT/bench_scorers.parquet``; returns the table."""
    import torch

    from workbench.progress import progress_bar

    cases = config.selected_cases()
    rows: list[dict[str, Any]] = []
    with progress_bar(len(cases), "bench scorers", quiet=quiet) as advance:
        for case in cases:
            rows.extend(_isolated(case, config) if config.isolate else measure_case(case, config))
            advance(1)
    table = pl.DataFrame(rows).with_columns(
        pl.lit(config.threads).alias("threads"),
        pl.lit(torch.__version__).alias("torch"),
        pl.lit(platform.processor() or platform.machine()).alias("machine"),
        pl.lit(__version__).alias("workbench_version"),
        pl.lit(str(asdict(config)["quick"])).alias("quick"),
    )
    out = Path(out_dir) / "bench_scorers.parquet"
    with atomic_path(out) as tmp:
        table.write_parquet(tmp)
    return table


def online_speedup(table: pl.DataFrame) -> float | None:
    """How many times faster the fused DE5 is than the loop over its members at batch 1."""

    def at(case: str) -> float | None:
        values = table.filter((pl.col("case") == case) & (pl.col("batch") == 1))["ms_per_frame"]
        return float(values[0]) if len(values) else None

    fused, loop = at("de5"), at("de5_loop")
    return loop / fused if fused and loop else None


def _main() -> None:
    """Child side of :func:`_isolated`: a pickled (case, config) on stdin, rows as JSON."""
    import json
    import pickle
    import sys

    case, config = pickle.loads(sys.stdin.buffer.read())
    print(json.dumps(measure_case(case, config)))


if __name__ == "__main__":
    _main()
