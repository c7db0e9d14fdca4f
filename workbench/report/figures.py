"""The report's figures (matplotlib, Agg backend), returned as PNG bytes."""

from __future__ import annotations

import io

import numpy as np
import polars as pl

from workbench.evaluation.protocols import ordered

OUTCOME_COLOURS = {"detected": "#2e7d32", "missed": "#c62828", "undetectable": "#9e9e9e"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return buffer.getvalue()


def f3_confidence_figure(curves: pl.DataFrame) -> bytes:
    """F3 (all benchmarks, mean over TTF) against the confidence level, one line per method and
    one panel per protocol (the paper's Fig. 5)."""
    plt = _pyplot()
    protocols = ordered(curves["protocol"].unique().to_list())
    fig, axes = plt.subplots(
        1, len(protocols), figsize=(5.5 * len(protocols), 3.6), squeeze=False, sharey=True
    )
    for ax, protocol in zip(axes[0], protocols, strict=True):
        sub = curves.filter(pl.col("protocol") == protocol)
        levels = sorted(sub["confidence"].unique().to_list())
        for method in sub["method"].unique().sort().to_list():
            m = sub.filter(pl.col("method") == method).sort("confidence")
            x = [levels.index(c) for c in m["confidence"].to_list()]
            ax.plot(x, (m["f3"] * 100).to_list(), marker="o", label=method)
        ax.set_xticks(range(len(levels)), [f"{c:g}" for c in levels])
        ax.set_xlabel("confidence level")
        ax.set_title(f"protocol {protocol}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("F3 (%)")
    axes[0][-1].legend(fontsize=7, loc="best")
    return _png(fig)


def timeline_figure(
    t_s: np.ndarray,
    score: np.ndarray,
    off_track: np.ndarray,
    threshold: float,
    failures: pl.DataFrame,
    fps: float,
    title: str,
) -> bytes:
    """One anomalous simulation: the score, the threshold, the off-track frames, each onset and
    its detection window (coloured by outcome) for every TTF.

    Args:
        t_s: ``(n,)`` frame times in seconds.
        score: ``(n,)`` per-frame scores (higher = more uncertain).
        off_track: ``(n,)`` bool.
        threshold: the threshold drawn.
        failures: rows of the ``failures`` table of this simulation, method and confidence.
        fps: frames per second, to place frame-numbered windows on the time axis.
        title: figure title.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 2.6))
    ax.plot(t_s, score, lw=0.7, color="#1565c0", label="score")
    ax.axhline(threshold, color="#ef6c00", lw=1, ls="--", label=f"threshold {threshold:.3g}")
    if off_track.any():
        top = np.nanmax(score) if np.isfinite(np.nanmax(score)) else 1.0
        ax.fill_between(
            t_s,
            0,
            top,
            where=off_track,
            color="#ffcdd2",
            alpha=0.6,
            step="mid",
            label="off track",
            lw=0,
        )
    ttfs = sorted(failures["ttf"].unique().to_list())
    for row in failures.iter_rows(named=True):
        onset = row["onset_t_ns"] / 1e9
        ax.axvline(onset, color="#b71c1c", lw=0.8)
        if row["window_start_ns"] is None:
            continue
        # the window holds frames up to window_end_ns: draw it to the end of that frame
        start, end = row["window_start_ns"] / 1e9, row["window_end_ns"] / 1e9 + 1.0 / fps
        level = ttfs.index(row["ttf"])
        ax.axvspan(
            start,
            end,
            ymin=0.02 + 0.08 * level,
            ymax=0.08 + 0.08 * level,
            color=OUTCOME_COLOURS[row["outcome"]],
            alpha=0.9,
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("score")
    ax.set_title(title, fontsize=9)
    handles = [plt.Line2D([], [], color=c, lw=6) for c in OUTCOME_COLOURS.values()]
    first = ax.legend(loc="upper left", fontsize=7)
    ax.add_artist(first)
    ax.legend(handles, [f"window: {k}" for k in OUTCOME_COLOURS], loc="upper right", fontsize=7)
    ax.grid(alpha=0.2)
    return _png(fig)


def intensity_figure(rows: pl.DataFrame) -> bytes:
    """Ramped runs: the condition's intensity at the first alarm against the intensity at the
    first failure, one marker per method; below the diagonal the alarm came first. Runs that
    never failed are drawn at the right edge (x = 1.05), runs never alarmed at the top."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4.6))
    markers = "osD^vP*X"
    for k, method in enumerate(rows["method"].unique().sort().to_list()):
        m = rows.filter(pl.col("method") == method)
        x = m["failure_intensity"].fill_null(1.05).to_numpy()
        y = m["alarm_intensity"].fill_null(1.05).to_numpy()
        ax.scatter(x, y, marker=markers[k % len(markers)], alpha=0.7, s=28, label=method)
    ax.plot([0, 1.05], [0, 1.05], color="#616161", lw=0.8, ls="--")
    ax.set_xlim(-0.02, 1.09)
    ax.set_ylim(-0.02, 1.09)
    ax.set_xlabel("intensity at the first failure (1.05: none)")
    ax.set_ylabel("intensity at the first alarm (1.05: none)")
    ax.grid(alpha=0.3)
    # outside the axes: the runs without a failure sit at the right edge
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return _png(fig)


def forest_figure(points: pl.DataFrame, reference: str = "always_anomalous") -> bytes:
    """F3 (all benchmarks, micro, mean over TTF) with its 95 % interval per method, one panel
    per protocol; references in grey, the ``reference``'s F3 as a dashed line, a method
    without interval as a dot."""
    plt = _pyplot()
    protocols = ordered(points["protocol"].unique().to_list())
    methods = sorted(points["method"].unique().to_list(), key=lambda m: (m == reference, m))
    fig, axes = plt.subplots(
        1,
        len(protocols),
        figsize=(5.0 * len(protocols), 0.45 * len(methods) + 1.4),
        squeeze=False,
        sharey=True,
    )
    for ax, protocol in zip(axes[0], protocols, strict=True):
        sub = {
            r["method"]: r
            for r in points.filter(pl.col("protocol") == protocol).iter_rows(named=True)
        }
        for y, method in enumerate(methods):
            row = sub.get(method)
            if row is None or row["f3"] is None:
                continue
            f3 = row["f3"] * 100
            # references grey, the methods blue: a method is read against them
            colour = "#757575" if row.get("kind", "method") == "reference" else "#1565c0"
            if method == reference:
                colour = "#424242"
            if row["f3_ci_low"] is not None and row["f3_ci_high"] is not None:
                err = [[f3 - row["f3_ci_low"] * 100], [row["f3_ci_high"] * 100 - f3]]
                ax.errorbar(f3, y, xerr=err, fmt="o", color=colour, capsize=3)
            else:
                ax.plot(f3, y, "o", color=colour)
            if method == reference:
                ax.axvline(f3, color=colour, linestyle="--", linewidth=1)
        ax.set_yticks(range(len(methods)), methods)
        ax.set_xlabel("F3 (%) with 95 % interval")
        ax.set_title(f"protocol {protocol}")
        ax.grid(alpha=0.3, axis="x")
    axes[0][0].invert_yaxis()
    return _png(fig)
