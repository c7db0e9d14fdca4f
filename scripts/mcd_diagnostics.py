"""MC-Dropout diagnostics from scored (derived) logs (issue 35, item 5; docs/scoring.md).

    .venv/bin/python scripts/mcd_diagnostics.py out/v3/independent/scored [more logs or folders]
        [--labels mcd_s32 mcd_s32_seed1 de5] [--condition fog] [--min-intensity 0]
        [--bootstrap 1000] [--seed 0] [--default-rate 0.05]

Per label (default: every MC-Dropout channel of the logs: scorer record ``mc_dropout``, or a
label starting with ``mcd`` in a log without records), one Markdown row:

- rate and seed: the seed from the ``_seed<K>`` suffix (none: 0), the dropout rate (``-`` for
  a label of another scorer, e.g. ``--labels mcd_s32 de5`` to set DE5 beside it) from the
  scorer record's ``rate``, else a ``_r<rate>`` suffix of the label, else ``-r<rate>`` in the
  model file's name, else ``--default-rate`` (study v3's default MC-Dropout is rate 0.05), else
  "as trained";
- Spearman's ρ between the per-frame score (the variance of the S passes) and |mean prediction|
  (``/uncertainty/<label>``'s ``mean`` field: the mean steering of the passes, what the network
  predicts; it is not the command the car executed, which another driver may give), over every
  frame and over the nominal runs' frames;
- the AUC of the condition's frames against nominal frames: positives are the frames of
  anomalous runs whose ``/sim/condition`` has a ``--condition`` term (``fog``, ``fog+rain``) at
  an intensity above ``--min-intensity`` (a run without the channel: every frame when its name
  has the term), negatives the frames of the nominal runs; below 0.5: the condition *lowers* the
  score; and the ratio of the two groups' median scores.

Intervals: 95 % percentile bootstrap over runs (``--bootstrap`` replicates, seed ``--seed``),
nominal and anomalous runs drawn with replacement apart, each run with all its frames: frames of
one run are not independent, runs are. A label whose channel has no ``mean`` field gets "no mean
recorded" for ρ (its AUC still stands).
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.errors import LogFormatError
from workbench.io import channels

MC_DROPOUT = "mc_dropout"
_SEED = re.compile(r"_seed(\d+)$")
_LABEL_RATE = re.compile(r"_r(\d+(?:\.\d+)?)(?:_seed\d+)?$")
_MODEL_RATE = re.compile(r"[-_]r(\d+(?:\.\d+)?)(?:[-_.]|$)")
TAILS = (0.025, 0.975)


def log_paths(inputs: list[Path]) -> list[Path]:
    """The ``.mcap`` files named or inside the folders named, sorted."""
    paths: list[Path] = []
    for p in inputs:
        if p.is_dir():
            paths += sorted(p.rglob("*.mcap"))
        elif p.is_file():
            paths.append(p)
        else:
            raise LogFormatError(f"{p}: no such log or folder")
    if not paths:
        raise LogFormatError(f"no .mcap log in {', '.join(map(str, inputs))}")
    return paths


def read_runs(paths: list[Path]) -> tuple[pl.DataFrame, dict[str, dict]]:
    """(every frame of every log: simulation, role, condition, condition_intensity and the
    score columns; label -> its scorer record, the first log's)."""
    from workbench.io import read_frame_table
    from workbench.io.derived import sidecar_source

    parts, records = [], {}
    for path in paths:
        source = sidecar_source(path)
        if source:
            raise LogFormatError(
                f"{path}: a scores-only sidecar of {source} (no /sim/condition): give the full"
                " derived logs (`workbench score` without --scores-only)"
            )
        table = read_frame_table(path)
        for label, record in table.scorers.items():
            records.setdefault(label, record)
        keep = ["simulation", "role", channels.CONDITION_NAME, channels.CONDITION_INTENSITY]
        df = table.with_identity()
        parts.append(df.select(*keep, pl.col(f"^{re.escape(channels.SCORE_PREFIX)}.*$")))
    return pl.concat(parts, how="diagonal_relaxed"), records


def mcd_labels(frames: pl.DataFrame, records: dict[str, dict]) -> list[str]:
    """The MC-Dropout labels of the logs (by scorer record, else by the ``mcd`` prefix)."""
    labels = channels.score_labels(frames.columns)
    return [
        label
        for label in labels
        if (records[label].get("scorer") == MC_DROPOUT if label in records else label[:3] == "mcd")
    ]


def rate_and_seed(label: str, record: dict | None, default_rate: float | None) -> tuple[str, int]:
    """(dropout rate as text, training seed) of a label (see the module docstring)."""
    seed = _SEED.search(label)
    config = (record or {}).get("config") or {}
    rate = config.get("rate")
    if rate is None and (m := _LABEL_RATE.search(label)):
        rate = float(m[1])
    if rate is None and (m := _MODEL_RATE.search(Path(str(config.get("model", ""))).stem)):
        rate = float(m[1])
    if rate is None:
        rate = default_rate
    return ("as trained" if rate is None else f"{rate:g}"), int(seed[1]) if seed else 0


def condition_mask(frames: pl.DataFrame, condition: str, min_intensity: float) -> np.ndarray:
    """Frames of anomalous runs under ``condition`` above ``min_intensity``; a run without
    ``/sim/condition`` by its name (every frame when a ``-`` part of it is the condition)."""
    terms = pl.col(channels.CONDITION_NAME).str.split("+").list.contains(condition)
    logged = terms & (pl.col(channels.CONDITION_INTENSITY) > min_intensity)
    by_name = pl.col("simulation").str.split("-").list.contains(condition)
    mask = pl.when(pl.col(channels.CONDITION_NAME).is_null()).then(by_name).otherwise(logged)
    return frames.select(((pl.col("role") == "anomalous") & mask).fill_null(False))[:, 0].to_numpy()


@dataclass
class Runs:
    """The frame indices of each nominal and of each anomalous run."""

    nominal: list[np.ndarray]
    anomalous: list[np.ndarray]

    @classmethod
    def of(cls, frames: pl.DataFrame) -> Runs:
        names = frames["simulation"].to_numpy()
        roles = frames["role"].to_numpy()
        nominal, anomalous = [], []
        for name in dict.fromkeys(names.tolist()):
            rows = np.flatnonzero(names == name)
            (nominal if roles[rows[0]] == "nominal" else anomalous).append(rows)
        return cls(nominal, anomalous)

    def draws(self, n: int, seed: int) -> list[np.ndarray]:
        """``n`` replicates, each the positions (in nominal + anomalous order) of the runs drawn:
        nominal and anomalous runs with replacement apart. Positions, not frames: a thousand
        replicates of a campaign's frames would not fit in memory."""
        rng = np.random.default_rng(seed)
        k, m = len(self.nominal), len(self.anomalous)
        return [
            np.concatenate([rng.integers(0, k, k), k + rng.integers(0, m, m)]) for _ in range(n)
        ]

    def frames(self, picked: np.ndarray) -> np.ndarray:
        """The frame indices of the runs at ``picked``."""
        runs = self.nominal + self.anomalous
        return np.concatenate([runs[i] for i in picked])


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    ok = ~(np.isnan(a) | np.isnan(b))
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return float("nan")
    return float(spearmanr(a[ok], b[ok]).statistic)


def _auc(score: np.ndarray, positive: np.ndarray, negative: np.ndarray) -> float:
    from workbench.evaluation.metrics import auc_roc

    return auc_roc(score[positive], score[negative])


def _with_interval(point: float, values: list[float]) -> tuple[float, float | None, float | None]:
    defined = np.asarray([v for v in values if not np.isnan(v)])
    if np.isnan(point) or defined.size == 0:
        return point, None, None
    low, high = np.quantile(defined, TAILS)
    return point, float(low), float(high)


def label_row(
    frames: pl.DataFrame, label: str, condition: np.ndarray, runs: Runs, draws: list[np.ndarray]
) -> dict:
    """One label's figures (points and intervals, see the module docstring)."""
    score = frames[channels.score_column(label)].cast(pl.Float64).fill_null(np.nan).to_numpy()
    mean_column = channels.score_column(label, "mean")
    has_mean = mean_column in frames.columns
    size = (
        np.abs(frames[mean_column].cast(pl.Float64).fill_null(np.nan).to_numpy())
        if has_mean
        else None
    )
    nominal = (frames["role"] == "nominal").to_numpy()
    scored = ~np.isnan(score)
    positive, negative = condition & scored, nominal & scored

    def figures(rows: np.ndarray) -> tuple[float, float, float]:
        s, pos, neg = score[rows], positive[rows], negative[rows]
        auc = _auc(s, pos, neg) if pos.any() and neg.any() else float("nan")
        if size is None:
            return float("nan"), float("nan"), auc
        m, nom = size[rows], nominal[rows]
        return _spearman(s, m), _spearman(s[nom], m[nom]), auc

    point = figures(np.arange(frames.height))
    replicates = [figures(runs.frames(picked)) for picked in draws]
    rho_all, rho_nominal, auc = (
        _with_interval(point[k], [r[k] for r in replicates]) for k in range(3)
    )
    medians = [np.median(score[m]) if m.any() else np.nan for m in (positive, negative)]
    return {
        "label": label,
        "has_mean": has_mean,
        "rho_all": rho_all,
        "rho_nominal": rho_nominal,
        "auc": auc,
        "median_ratio": medians[0] / medians[1] if medians[1] else float("nan"),
        "n_condition": int(positive.sum()),
        "n_nominal": int(negative.sum()),
    }


def _cell(figure: tuple[float, float | None, float | None]) -> str:
    value, low, high = figure
    if np.isnan(value):
        return "n/a"
    return f"{value:.2f}" if low is None else f"{value:.2f} [{low:.2f}, {high:.2f}]"


def markdown_table(rows: list[dict], condition: str) -> list[str]:
    """The rows as a Markdown table."""
    header = [
        "label", "rate", "seed", "Spearman ρ(variance, abs(mean)), all frames [95 % CI]",
        "ρ, nominal frames [95 % CI]", f"AUC {condition} vs nominal frames [95 % CI]",
        f"median variance {condition} / nominal", f"{condition} frames", "nominal frames",
    ]  # fmt: skip
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        rho = [_cell(r["rho_all"]), _cell(r["rho_nominal"])]
        if not r["has_mean"]:
            rho = ["no mean recorded"] * 2
        ratio = "n/a" if np.isnan(r["median_ratio"]) else f"{r['median_ratio']:.2f}"
        cells = [f"`{r['label']}`", r["rate"], r["seed"], *rho, _cell(r["auc"]), ratio]
        lines.append("| " + " | ".join(map(str, [*cells, r["n_condition"], r["n_nominal"]])) + " |")
    return lines


def diagnostics(
    frames: pl.DataFrame,
    records: dict[str, dict],
    labels: list[str] | None = None,
    *,
    condition: str = "fog",
    min_intensity: float = 0.0,
    bootstrap: int = 1000,
    seed: int = 0,
    default_rate: float | None = None,
) -> list[dict]:
    """One row per label (default: :func:`mcd_labels`), in the order given."""
    labels = labels or mcd_labels(frames, records)
    present = channels.score_labels(frames.columns)
    missing = [label for label in labels if label not in present]
    if missing:
        raise LogFormatError(
            f"no /uncertainty/<label> channel for {', '.join(missing)} in the logs"
            f" (their labels: {', '.join(present) or 'none'})"
        )
    mask = condition_mask(frames, condition, min_intensity)
    runs = Runs.of(frames)
    draws = runs.draws(bootstrap, seed)
    dropout = set(mcd_labels(frames, records))
    rows = []
    for label in labels:
        row = label_row(frames, label, mask, runs, draws)
        row["rate"], row["seed"] = rate_and_seed(label, records.get(label), default_rate)
        if label not in dropout:  # another scorer beside them (de5): no dropout rate
            row["rate"] = "-"
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", type=Path, nargs="+")
    parser.add_argument("--labels", nargs="+")
    parser.add_argument("--condition", default="fog")
    parser.add_argument("--min-intensity", type=float, default=0.0)
    parser.add_argument("--bootstrap", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--default-rate", type=float)
    args = parser.parse_args(argv)
    try:
        frames, records = read_runs(log_paths(args.logs))
        rows = diagnostics(
            frames, records, args.labels, condition=args.condition,
            min_intensity=args.min_intensity, bootstrap=args.bootstrap, seed=args.seed,
            default_rate=args.default_rate,
        )  # fmt: skip
    except LogFormatError as error:
        print(f"mcd_diagnostics: {error}", file=sys.stderr)
        return 1
    if not rows:
        print("mcd_diagnostics: no MC-Dropout channel in the logs (--labels names others)")
        return 1
    print("\n".join(markdown_table(rows, args.condition)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
