"""Time the evaluation of the whole shared ICST 2024 set and measure what the protocol changes.

Usage: .venv/bin/python bench/bench_evaluation.py [DATA_DIR] [--repeat N]

Prints, from one run: the time to build the frame tables, to evaluate every model with both
protocols (best of N), per protocol, and the change of recall and F3 between the faithful
(icst2024) and the corrected protocol per model and benchmark (macro: averaged over
simulations, then over TTF and confidence levels; ``workbench.evaluation.headlines``), with the
corrected F3 also computed from the nominal false alarms only, which separates correction 5
(false alarms on anomalous runs) from the rest.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import polars as pl

from workbench.evaluation import EvaluationConfig, evaluate_frames, offtrack, protocol_names
from workbench.evaluation.headlines import protocol_deltas
from workbench.evaluation.metrics import metric_exprs
from workbench.evaluation.protocols import CORRECTED, FAITHFUL
from workbench.io import icst2024, icst2024_published
from workbench.pipeline.replicate import ReplicateOptions, rebuilt_off_track

DEFAULT = Path(__file__).resolve().parents[1] / ".." / "shared" / "icst2024"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("data_dir", nargs="?", default=str(DEFAULT))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    t0 = time.perf_counter()
    files = icst2024.find_score_files(args.data_dir)
    onsets = icst2024.read_failures(args.data_dir)
    published = icst2024_published.read_published_results(
        icst2024_published.published_folder(args.data_dir)
    )
    runs = rebuilt_off_track(onsets, published, ReplicateOptions())  # as `replicate` does
    rebuild_s = time.perf_counter() - t0

    def off_track(name: str, n_frames: int):
        return offtrack.off_track_series(n_frames, onsets[name], runs.runs[name])

    models = sorted(files["model"].unique().to_list())
    frames = {
        m: icst2024.frame_table(
            files.filter(pl.col("model") == m), onsets, fps=35, off_track=off_track
        )
        for m in models
    }
    read_s = time.perf_counter() - t0
    n_sims = frames[models[0]]["simulation"].n_unique()
    base = EvaluationConfig(fps=35, calibration=icst2024.CALIBRATION)
    configs = {p: replace(base, protocol=p) for p in protocol_names()}
    evaluate_frames(frames[models[0]], configs[FAITHFUL], compare=False)  # warm-up: imports, scipy

    best: dict[str, float] = {}
    summaries = []
    for repeat in range(args.repeat):
        for protocol, config in configs.items():
            t = time.perf_counter()
            out = [evaluate_frames(frames[m], config) for m in models]
            best[protocol] = min(best.get(protocol, float("inf")), time.perf_counter() - t)
            if repeat == 0:
                summaries += [
                    r.summary.with_columns(pl.lit(m).alias("model"))
                    for m, r in zip(models, out, strict=True)
                ]
    total = sum(best.values())
    print(
        f"data: {len(models)} models, {n_sims} simulations,"
        f" {len(base.confidences)} confidence levels, {len(base.ttfs)} TTF"
    )
    print(
        f"read + build frame tables: {read_s:.2f} s (of which rebuilding the off-track runs"
        f" from the published undetectable sets {rebuild_s:.2f} s)"
    )
    for protocol, seconds in best.items():
        print(
            f"evaluate, protocol {protocol}: {seconds:.2f} s (best of {args.repeat};"
            f" {seconds / len(models):.2f} s per model)"
        )
    print(f"evaluate, both protocols, all models: {total:.2f} s")

    summary = pl.concat(summaries, how="diagonal_relaxed")
    print("\nrecall and F3 (percent), mean over simulations, TTF (1, 2, 3) and confidence levels:")
    with pl.Config(
        tbl_rows=100,
        tbl_cols=20,
        fmt_str_lengths=40,
        tbl_width_chars=220,
        tbl_hide_dataframe_shape=True,
        tbl_hide_column_data_types=True,
    ):
        print(delta_table(summary))


def delta_table(summary: pl.DataFrame) -> pl.DataFrame:
    """The protocol deltas per model and benchmark (percent), and the corrected F3 with the
    false alarms of the nominal runs only."""
    corrected = summary.filter(
        (pl.col("protocol") == CORRECTED)
        & (pl.col("level") == "simulation")
        & pl.col("ttf").is_not_null()
    )
    nominal_fp = (
        corrected.with_columns(pl.col("fp_nominal").alias("fp"), pl.col("tn_nominal").alias("tn"))
        .select("model", "benchmark", *[e for e in metric_exprs() if e.meta.output_name() == "f3"])
        .group_by("model", "benchmark")
        .agg(pl.col("f3").mean().alias("f3_nominal_fp"))
    )
    deltas = protocol_deltas(summary, "model").join(nominal_fp, on=["model", "benchmark"])

    def percent(expr: pl.Expr, name: str) -> pl.Expr:
        return (expr * 100).round(1).alias(name)

    return deltas.select(
        "model",
        "benchmark",
        percent(pl.col(f"recall_{FAITHFUL}"), "Re faithful"),
        percent(pl.col(f"recall_{CORRECTED}"), "Re corrected"),
        percent(pl.col("delta_recall"), "dRe"),
        percent(pl.col(f"f3_{FAITHFUL}"), "F3 faithful"),
        percent(pl.col(f"f3_{CORRECTED}"), "F3 corrected"),
        percent(pl.col("delta_f3"), "dF3"),
        percent(pl.col("f3_nominal_fp") - pl.col(f"f3_{FAITHFUL}"), "dF3 w/o anomalous FP"),
    ).sort("model", "benchmark")


if __name__ == "__main__":
    main()
