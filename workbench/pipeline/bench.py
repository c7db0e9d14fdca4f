"""`workbench bench scorers`: the cost of every scorer (the paper's RQ4), measured in one run.

For each case (DE 5/10/50 fused and as a loop over members, MC-Dropout S 32/64/128, SelfOracle,
ThirdEye) and each batch size (1 = online monitoring, 64 = offline): the median (and best)
milliseconds per frame, preprocessing included; the peak resident memory of a fresh process that
only builds and runs that scorer; the model size. Beside it, measured in the same process: the
fp32 matrix-multiply rate, the scorer's FLOPs per frame (convolutions and dense layers only), the
lower bound they imply (FLOPs / rate) and the ratio measured / bound. The machine is shared and
its speed drifts, so every timed call is paired with a matrix product timed right after it, and
the ratio is the median over calls. Models are randomly initialised (the cost does not depend on
the weights); frames are random 160x320 RGB images (the simulator's camera).
"""

from __future__ import annotations

import platform
import resource
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from workbench import __version__
from workbench.errors import ConfigError
from workbench.io.atomic import atomic_path

FRAME_SHAPE = (160, 320, 3)


@dataclass(frozen=True)
class BenchCase:
    """One scorer configuration to measure."""

    name: str  # row label, e.g. de5, de5_loop, mcd_s32
    scorer: str  # deep_ensemble, mc_dropout, selforacle, thirdeye
    size: int = 0  # members (DE), samples (MC-Dropout), smooth samples (ThirdEye)
    fused: bool = True


FULL_CASES = (
    BenchCase("de5", "deep_ensemble", 5),
    BenchCase("de5_loop", "deep_ensemble", 5, fused=False),
    BenchCase("de10", "deep_ensemble", 10),
    BenchCase("de10_loop", "deep_ensemble", 10, fused=False),
    BenchCase("de50", "deep_ensemble", 50),
    BenchCase("de50_loop", "deep_ensemble", 50, fused=False),
    BenchCase("mcd_s32", "mc_dropout", 32),
    BenchCase("mcd_s64", "mc_dropout", 64),
    BenchCase("mcd_s128", "mc_dropout", 128),
    BenchCase("selforacle", "selforacle"),
    BenchCase("thirdeye", "thirdeye", 20),
)
QUICK_CASES = (
    BenchCase("de5", "deep_ensemble", 5),
    BenchCase("de5_loop", "deep_ensemble", 5, fused=False),
    BenchCase("mcd_s8", "mc_dropout", 8),
    BenchCase("selforacle", "selforacle"),
    BenchCase("thirdeye", "thirdeye", 4),
)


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
        if self.min_calls < 1 or self.threads < 1 or not self.batch_sizes or min(self.batch_sizes) < 1:
            raise ConfigError("bench: min_calls, threads and batch sizes must be >= 1")

    @classmethod
    def quick_config(cls, threads: int = 1) -> BenchScorersConfig:
        return cls(quick=True, batch_sizes=(1, 8), min_calls=2, min_seconds=0.0, threads=threads, isolate=False)

    def selected_cases(self) -> tuple[BenchCase, ...]:
        return self.cases or (QUICK_CASES if self.quick else FULL_CASES)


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
    """A scorer of ``case`` with randomly initialised models."""
    import torch

    from workbench.models.dave2 import Dave2, Dave2Config
    from workbench.models.selforacle import SelfOracleVAE
    from workbench.scoring.deep_ensemble import DeepEnsembleConfig, DeepEnsembleScorer
    from workbench.scoring.mc_dropout import MCDropoutConfig, MCDropoutScorer
    from workbench.scoring.selforacle import SelfOracleScorer, SelfOracleScorerConfig
    from workbench.scoring.thirdeye import ThirdEyeConfig, ThirdEyeScorer

    torch.manual_seed(seed)
    if case.scorer == "deep_ensemble":
        return DeepEnsembleScorer(DeepEnsembleConfig(fused=case.fused), [Dave2() for _ in range(case.size)])
    if case.scorer == "mc_dropout":
        return MCDropoutScorer(MCDropoutConfig(samples=case.size), Dave2(Dave2Config(dropout_rate=0.1)))
    if case.scorer == "selforacle":
        return SelfOracleScorer(SelfOracleScorerConfig(), SelfOracleVAE())
    if case.scorer == "thirdeye":
        return ThirdEyeScorer(ThirdEyeConfig(smooth_samples=case.size), Dave2())
    raise ConfigError(f"bench: unknown scorer '{case.scorer}'")


def model_bytes(scorer: Any) -> int:
    """fp32 bytes of the networks the scorer loads (its checkpoint sizes, not fused copies)."""
    modules = list(getattr(scorer, "members", [])) or [scorer.model]
    return sum(p.numel() * p.element_size() for m in modules for p in m.parameters())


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
                "scorer": case.scorer,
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
                "model_mb": model_bytes(scorer) / 1e6,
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
    import subprocess
    import sys

    request = json.dumps({"case": asdict(case), "config": {**asdict(config), "cases": []}})
    done = subprocess.run(
        [sys.executable, "-m", "workbench.pipeline.bench"], input=request, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise ConfigError(f"bench case {case.name} failed: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_scorers(config: BenchScorersConfig, out_dir: str | Path, *, quiet: bool = True) -> pl.DataFrame:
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
    """Child side of :func:`_isolated`: one case from stdin, its rows as JSON on stdout."""
    import json
    import sys

    request = json.loads(sys.stdin.read())
    config_fields = request["config"]
    config_fields["batch_sizes"] = tuple(config_fields["batch_sizes"])
    config_fields["cases"] = ()
    rows = measure_case(BenchCase(**request["case"]), BenchScorersConfig(**config_fields))
    print(json.dumps(rows))


if __name__ == "__main__":
    _main()
