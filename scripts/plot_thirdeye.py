"""ThirdEye variants' scores around the failures of the sample logs (docs/scoring.md).

Usage: .venv/bin/python scripts/plot_thirdeye.py --out docs/images/thirdeye_scores.png \
           RESULTS_DIR:SCORER[:TITLE] ... [--maps docs/images/thirdeye_maps.png LOG:FRAME ...]

Each ``RESULTS_DIR`` is a ``workbench evaluate`` output (corrected protocol) whose frame table
holds ``score:SCORER``. One row per variant, one column per anomalous simulation: the score
against time, failure onsets (red lines), off-track frames (red shade), the 1-s detection
windows before each onset (blue shade), and in grey the range of the nominal windows' maxima
(the negatives of the window AUC, whose value at TTF 1 s is in the row's label).

Printed per variant and anomalous simulation: the median of its eligible windows' maxima (the
windows that can be false alarms: on track, not before a failure) over the nominal windows'
median ("level"), the share of its eligible windows above every nominal window, the AUC of its
detection windows against the nominal windows (its part of the window AUC) and against its own
eligible windows ("within-log AUC": does the score rise
before failures, beside any shift of the whole log).

``--cte SCORED_DIR:SCORER[:TITLE] ...`` prints, per derived log of the folder, the Spearman
correlation between the score and the car's distance from the lane centre (|cte|) over its
on-track frames.

``--maps FILE LOG:FRAME ...`` also draws those camera frames of the logs with their attention
maps for ``input=model`` and ``input=upstream`` (the default DAVE-2; each frame scored alone,
so with the noise of frame index 0: its ``avg`` differs from the logged one by the noise).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import polars as pl


def _variant(text: str) -> tuple[Path, str, str]:
    folder, scorer, *title = text.split(":")
    return Path(folder), scorer, title[0] if title else scorer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variants", nargs="+", type=_variant, help="RESULTS_DIR:SCORER[:TITLE]")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--ttf", type=float, default=1.0)
    parser.add_argument("--maps", nargs="+", metavar="FILE LOG:FRAME", default=None)
    parser.add_argument("--cte", nargs="+", type=_variant, default=(), metavar="DIR:SCORER")
    args = parser.parse_args()
    for folder, scorer, title in args.cte:
        _print_cte_correlation(folder, scorer, title)
    if args.maps:
        _plot_maps(Path(args.maps[0]), args.maps[1:])

    first = pl.read_parquet(args.variants[0][0] / "frames.parquet")
    simulations = first.filter(pl.col("role") == "anomalous")["simulation"].unique().sort()
    fig, axes = plt.subplots(
        len(args.variants),
        len(simulations),
        figsize=(4.2 * len(simulations), 2.3 * len(args.variants)),
        sharex="col",
        squeeze=False,
    )
    for row, (folder, scorer, title) in enumerate(args.variants):
        frames = pl.read_parquet(folder / "frames.parquet")
        windows = pl.read_parquet(folder / "windows.parquet").filter(pl.col("scorer") == scorer)
        failures = pl.read_parquet(folder / "failures.parquet").filter(
            (pl.col("scorer") == scorer) & (pl.col("ttf") == args.ttf)
        )
        failures = failures.filter(pl.col("confidence") == failures["confidence"].min())
        auc = pl.read_parquet(folder / "auc.parquet").filter(
            (pl.col("level") == "window")
            & (pl.col("scorer") == scorer)
            & (pl.col("ttf") == args.ttf)
        )
        nominal = windows.filter(pl.col("role") == "nominal")["value"].drop_nulls().to_numpy()
        for col, simulation in enumerate(simulations):
            ax = axes[row][col]
            sim = frames.filter(pl.col("simulation") == simulation).sort("frame")
            t = sim["t_ns"].to_numpy() / 1e9
            ax.axhspan(nominal.min(), nominal.max(), color="0.85", label="nominal window maxima")
            ax.plot(t, sim[f"score:{scorer}"].to_numpy(), lw=0.8, color="k")
            off = sim["off_track"].to_numpy()
            ax.fill_between(
                t, 0, 1, where=off, color="red", alpha=0.15, transform=ax.get_xaxis_transform()
            )
            for f in failures.filter(pl.col("simulation") == simulation).iter_rows(named=True):
                ax.axvline(f["onset_t_ns"] / 1e9, color="red", lw=1)
                if f["window_start_ns"] is not None:
                    ax.axvspan(
                        f["window_start_ns"] / 1e9,
                        f["window_end_ns"] / 1e9,
                        color="tab:blue",
                        alpha=0.25,
                    )
            if row == 0:
                ax.set_title(simulation, fontsize=10)
            if col == 0:
                value = auc["auc_roc"][0] if len(auc) else float("nan")
                ax.set_ylabel(f"{title}\nwindow AUC {value:.2f}", fontsize=8)
            if row == len(args.variants) - 1:
                ax.set_xlabel("time (s)")
            ax.tick_params(labelsize=7)
    fig.suptitle(
        f"ThirdEye around failures (red: onsets, off track; blue: {args.ttf:g}-s windows before "
        "onsets; grey: range of nominal 1-s window maxima)",
        fontsize=9,
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")
    for folder, scorer, title in args.variants:
        _print_levels(folder, scorer, title, simulations, args.ttf)


def _print_cte_correlation(folder: Path, scorer: str, title: str) -> None:
    from scipy.stats import spearmanr

    from workbench.io import read_frame_table

    parts = []
    for log in sorted(folder.glob("*.mcap")):
        frames = read_frame_table(log).df.filter(~pl.col("off_track"))
        rho = spearmanr(frames[f"score:{scorer}"].to_numpy(), frames["cte"].abs().to_numpy())[0]
        parts.append(f"{log.stem} {rho:+.2f}")
    print(f"{title} | Spearman rho(score, |cte|) on track: " + ", ".join(parts))


def _plot_maps(out: Path, cases: list[str]) -> None:
    from workbench.io.log_reader import LogReader
    from workbench.scoring import parse_scorer_spec

    fig, axes = plt.subplots(len(cases), 3, figsize=(9, 1.9 * len(cases)), squeeze=False)
    for row, case in enumerate(cases):
        log, frame = case.rsplit(":", 1)
        with LogReader(log) as reader:
            for batch in reader.iter_camera(batch_size=64):
                if int(frame) in batch.frame:
                    image = batch.decode(log)[list(batch.frame).index(int(frame))]
                    break
        axes[row][0].imshow(image)
        axes[row][0].set_ylabel(f"{Path(log).stem} {frame}", fontsize=8)
        for col, source in enumerate(("model", "upstream"), start=1):
            scorer = parse_scorer_spec(f"thirdeye:input={source}").build()
            attention = scorer.attention_maps(image[None])[0]
            axes[row][col].imshow(attention, cmap="inferno", vmin=0, vmax=1)
            axes[row][col].set_title(f"input={source}: avg {attention.mean():.3f}", fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(out, dpi=70)
    print(f"wrote {out}")


def _print_levels(folder: Path, scorer: str, title: str, simulations, ttf: float) -> None:
    from workbench.evaluation.metrics import auc_roc

    windows = pl.read_parquet(folder / "windows.parquet").filter(pl.col("scorer") == scorer)
    failures = pl.read_parquet(folder / "failures.parquet").filter(
        (pl.col("scorer") == scorer) & (pl.col("ttf") == ttf)
    )
    failures = failures.filter(pl.col("confidence") == failures["confidence"].min())
    nominal = windows.filter(pl.col("role") == "nominal")["value"].drop_nulls().to_numpy()
    for simulation in simulations:
        own = windows.filter((pl.col("simulation") == simulation) & pl.col("eligible"))
        own = own["value"].drop_nulls().to_numpy()
        before = failures.filter(pl.col("simulation") == simulation)["window_score"]
        before = before.drop_nulls().to_numpy()
        print(
            f"{title} | {simulation}: level {np.median(own) / np.median(nominal):.2f}, "
            f"{np.mean(own > nominal.max()):.0%} of {len(own)} eligible windows above every "
            f"nominal one, AUC against nominal {auc_roc(before, nominal):.2f}, "
            f"within-log AUC {auc_roc(before, own):.2f} ({len(before)} failures)"
        )


if __name__ == "__main__":
    main()
