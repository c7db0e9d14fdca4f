"""The single-pass predictors beside DE5 on evaluated logs (docs/scoring.md, issue 28).

Usage: .venv/bin/python scripts/single_pass_tables.py RESULTS_DIR [--scored SCORED_DIR]

``RESULTS_DIR`` is a ``workbench evaluate`` output (corrected protocol). Printed per scorer: the
confidence with the best F3 (micro over all simulations, mean over TTF, as ``evaluate``'s
summary), its F3 minus always_anomalous's at that confidence with a bootstrap 95% interval
(failures and windows resampled, thresholds fixed; the confidence is picked on the same logs,
which favours the scorer), the window AUC against the nominal windows (``auc.parquet``, mean
over TTF) and against anomalous negatives (the eligible windows of anomalous runs: those that
can be false alarms), per TTF with a bootstrap 95% interval (2,000 resamples of positives and
negatives, seed 0).
Then the ``always_anomalous`` reference, by hand from the same counts: it alarms on every window
of an anomalous run and never on a nominal one, so it detects every detectable failure and
raises a false alarm on every eligible window of an anomalous run.

``--scored SCORED_DIR`` (the derived logs) adds per scorer and anomalous simulation at TTF 1 s:
the median of its eligible windows over the nominal windows' median ("level"), its detection
windows' AUC against the nominal windows and within their own log, and Spearman's rho between
the score and |cte| over its on-track frames.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import polars as pl

TTFS = (1.0, 2.0, 3.0)


def auc_roc(positives: np.ndarray, negatives: np.ndarray) -> float:
    """P(positive > negative) + 0.5 P(tie): the Mann-Whitney AUC."""
    pos, neg = np.asarray(positives)[:, None], np.asarray(negatives)[None, :]
    return float(np.mean((pos > neg) + 0.5 * (pos == neg)))


def detection_scores(failures: pl.DataFrame, scorer: str, ttf: float, sim: str | None = None):
    rows = failures.filter(
        (pl.col("scorer") == scorer)
        & (pl.col("ttf") == ttf)
        & (pl.col("outcome") != "undetectable")
    )
    if sim is not None:
        rows = rows.filter(pl.col("simulation") == sim)
    # in a fixed order: the bootstrap draws by position
    rows = rows.unique(["simulation", "failure"]).sort(["simulation", "failure"])
    return rows["window_score"].to_numpy()


def f3_of(detected: np.ndarray, false_alarms: int, anomalous_windows: int) -> tuple[float, float]:
    """Mean over TTF of F3 and of always_anomalous's F3: ``detected`` is (failures, TTF), 1
    detected, 0 missed, NaN undetectable; ``false_alarms`` the windows alarmed."""
    scores, reference = [], []
    for column in detected.T:
        valid = column[~np.isnan(column)]
        tp, positives = float(valid.sum()), len(valid)
        precision = tp / (tp + false_alarms) if tp + false_alarms else 0.0
        recall = tp / positives if positives else 0.0
        scores.append(10 * precision * recall / (9 * precision + recall) if tp else 0.0)
        always = positives / (positives + anomalous_windows) if positives else 0.0
        reference.append(10 * always / (9 * always + 1) if positives else 0.0)
    return float(np.mean(scores)), float(np.mean(reference))


def f3_gain(results: Path, scorer: str, confidence: float, f3: float) -> str:
    """F3 minus always_anomalous's (mean over TTF) at ``confidence``, with a bootstrap 95%
    interval: failures, nominal and eligible anomalous windows resampled (2,000 times, seed 0),
    the thresholds fixed (calibrated once on the nominal run)."""
    failures = pl.read_parquet(results / "failures.parquet").filter(
        (pl.col("scorer") == scorer) & (pl.col("confidence") == confidence)
    )
    windows = pl.read_parquet(results / "windows.parquet").filter(pl.col("scorer") == scorer)
    [threshold] = (
        pl.read_parquet(results / "thresholds.parquet")
        .filter((pl.col("scorer") == scorer) & (pl.col("confidence") == confidence))["threshold"]
        .to_list()
    )
    outcome = {"detected": 1.0, "missed": 0.0, "undetectable": np.nan}
    table = failures.with_columns(pl.col("outcome").replace_strict(outcome, default=None))
    detected = (
        table.pivot("ttf", index=["simulation", "failure"], values="outcome")
        .sort(["simulation", "failure"])
        .select([str(t) for t in TTFS])
        .to_numpy()
        .astype(np.float64)
    )
    nominal = windows.filter(pl.col("role") == "nominal")["value"].to_numpy() > threshold
    anomalous = windows.filter((pl.col("role") == "anomalous") & pl.col("eligible"))
    anomalous = anomalous["value"].to_numpy() > threshold
    mine, always = f3_of(detected, int(nominal.sum() + anomalous.sum()), len(anomalous))
    assert abs(mine - f3) < 1e-9, (scorer, mine, f3)  # the same counts as evaluate's
    rng = np.random.default_rng(0)
    gains = []
    for _ in range(2000):
        d = detected[rng.integers(0, len(detected), len(detected))]
        n = nominal[rng.integers(0, len(nominal), len(nominal))]
        a = anomalous[rng.integers(0, len(anomalous), len(anomalous))]
        mine_b, always_b = f3_of(d, int(n.sum() + a.sum()), len(a))
        gains.append(mine_b - always_b)
    low, high = np.percentile(gains, [2.5, 97.5])
    return f"{mine - always:+.3f} [{low:+.3f}, {high:+.3f}]"


def scorer_rows(results: Path) -> None:
    summary = pl.read_parquet(results / "summary.parquet")
    failures = pl.read_parquet(results / "failures.parquet")
    windows = pl.read_parquet(results / "windows.parquet")
    auc = pl.read_parquet(results / "auc.parquet").filter(pl.col("level") == "window")
    micro = summary.filter(
        (pl.col("level") == "all") & (pl.col("averaging") == "micro") & pl.col("ttf").is_not_null()
    )
    print(
        "scorer       best conf   F3     F3 - always_anomalous [95% CI]   AUC vs nominal   "
        "AUC vs anomalous negatives [95% CI]"
    )
    scorers = sorted(micro["scorer"].unique())
    for scorer in scorers:
        mean_f3 = (
            micro.filter(pl.col("scorer") == scorer).group_by("confidence").agg(pl.col("f3").mean())
        )
        best = mean_f3.sort(["f3", "confidence"], descending=[True, False]).row(0, named=True)
        negatives = anomalous_negatives(windows, scorer)["value"].to_numpy()
        rng = np.random.default_rng(0)  # per scorer: its interval does not depend on the others
        cells = []
        for ttf in TTFS:
            pos = detection_scores(failures, scorer, ttf)
            boot = [
                auc_roc(rng.choice(pos, len(pos)), rng.choice(negatives, len(negatives)))
                for _ in range(2000)
            ]
            low, high = np.percentile(boot, [2.5, 97.5])
            cells.append(f"{auc_roc(pos, negatives):.2f} [{low:.2f}, {high:.2f}]")
        nominal = auc.filter(pl.col("scorer") == scorer)["auc_roc"].mean()
        print(
            f"{scorer:12s} {best['confidence']:<10} {best['f3']:.3f}  "
            f"{f3_gain(results, scorer, best['confidence'], best['f3']):31s}  {nominal:.2f}"
            f"             {' / '.join(cells)}"
        )
    counts = micro.filter(pl.col("scorer") == scorers[0]).unique("ttf").sort("ttf")
    f3s = []
    for row in counts.iter_rows(named=True):
        tp, fp = row["tp"] + row["fn"], row["fp_anomalous"] + row["tn_anomalous"]
        precision = tp / (tp + fp)
        f3s.append(10 * precision / (9 * precision + 1))
        print(f"always_anomalous TTF {row['ttf']:g} s: TP {tp}, FP {fp}, F3 {f3s[-1]:.3f}")
    print(f"always_anomalous F3 mean over TTF {np.mean(f3s):.3f}")


def anomalous_negatives(windows: pl.DataFrame, scorer: str) -> pl.DataFrame:
    """The eligible windows of the anomalous runs, in a fixed order (simulation, window)."""
    rows = windows.filter(
        (pl.col("scorer") == scorer) & (pl.col("role") == "anomalous") & pl.col("eligible")
    )
    return rows.sort(["simulation", "window"])


def paired_auc_rows(results: Path, baseline: str = "de5") -> None:
    """Per scorer and TTF: its AUC against anomalous negatives minus the baseline's, with a
    paired bootstrap 95% interval (the same failures and windows drawn for both)."""
    failures = pl.read_parquet(results / "failures.parquet")
    windows = pl.read_parquet(results / "windows.parquet")
    if baseline not in set(windows["scorer"]):
        return
    print(f"AUC vs anomalous negatives minus {baseline}'s, paired bootstrap [95% CI], TTF 1/2/3 s")
    base_windows = anomalous_negatives(windows, baseline)
    for scorer in sorted(set(windows["scorer"]) - {baseline}):
        mine_windows = anomalous_negatives(windows, scorer)
        keys = ["simulation", "window"]
        assert mine_windows.select(keys).equals(base_windows.select(keys)), scorer
        neg = (mine_windows["value"].to_numpy(), base_windows["value"].to_numpy())
        rng = np.random.default_rng(0)
        cells = []
        for ttf in TTFS:
            pos = (
                detection_scores(failures, scorer, ttf),
                detection_scores(failures, baseline, ttf),
            )
            assert len(pos[0]) == len(pos[1]), scorer  # detectability is the run's, not a score's
            diffs = []
            for _ in range(2000):
                i = rng.integers(0, len(pos[0]), len(pos[0]))
                j = rng.integers(0, len(neg[0]), len(neg[0]))
                diffs.append(auc_roc(pos[0][i], neg[0][j]) - auc_roc(pos[1][i], neg[1][j]))
            low, high = np.percentile(diffs, [2.5, 97.5])
            point = auc_roc(pos[0], neg[0]) - auc_roc(pos[1], neg[1])
            cells.append(f"{point:+.2f} [{low:+.2f}, {high:+.2f}]")
        print(f"{scorer:12s} {' / '.join(cells)}")


def per_log_rows(results: Path, scored: Path) -> None:
    from scipy.stats import spearmanr

    from workbench.io.frame_table import read_frame_table

    failures = pl.read_parquet(results / "failures.parquet")
    windows = pl.read_parquet(results / "windows.parquet")
    anomalous = sorted(windows.filter(pl.col("role") == "anomalous")["simulation"].unique())
    tables = {p.stem: read_frame_table(p).df for p in sorted(scored.glob("*.mcap"))}
    for scorer in sorted(windows["scorer"].unique()):
        mine = windows.filter(pl.col("scorer") == scorer)
        nominal = mine.filter(pl.col("role") == "nominal")["value"]
        for sim in anomalous:
            own = mine.filter((pl.col("simulation") == sim) & pl.col("eligible"))["value"]
            pos = detection_scores(failures, scorer, 1.0, sim)
            on_track = tables[sim].filter(~pl.col("off_track"))
            rho = spearmanr(on_track[f"score:{scorer}"], on_track["cte"].abs()).statistic
            print(
                f"{scorer:12s} {sim:9s} level {own.median() / nominal.median():6.2f}  "
                f"AUC vs nominal {auc_roc(pos, nominal.to_numpy()):.2f}  "
                f"within-log {auc_roc(pos, own.to_numpy()):.2f}  rho(|cte|) {rho:+.2f}  "
                f"({len(pos)} failures)"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--scored", type=Path, default=None)
    args = parser.parse_args()
    scorer_rows(args.results)
    paired_auc_rows(args.results)
    if args.scored is not None:
        per_log_rows(args.results, args.scored)


if __name__ == "__main__":
    main()
