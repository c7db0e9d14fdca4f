"""The spread of each method over its training seeds (benchmark study v3, issue 35), from the
tables of one ``workbench evaluate --protocol both`` results folder.

    .venv/bin/python scripts/seed_spread.py out/v3/independent/results [--confidence 0.999]

Labels are grouped by method by stripping a ``_seed<K>`` suffix (``de5_seed1`` -> ``de5``,
seed 1; a label without one is seed 0: study-v3-plan.md). Per label, under the corrected
protocol at ``--confidence`` (the paper's 0.999 by default, chosen before any result): F3 over
every anomalous run (micro, mean over TTF; ``summary``, level ``all``) with its 95 % cluster
bootstrap interval, the F3 margin over ``always_anomalous`` with its paired interval
(``margins``), the window AUC-ROC against anomalous negatives per TTF with its interval
(``auc``, ``window_anomalous``: the pooled ``all`` row with several benchmarks) and the claims
rule's verdict at that level (:func:`workbench.report.claims.predictor_verdicts`). Every
interval is the one ``evaluate`` wrote; none is drawn here. Then per method: how many seeds, and
the min–max over them of F3, the margin and each AUC, and how many seeds are predictors.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from quoted_figures import STUDY_METHODS

from workbench.errors import ConfigError
from workbench.evaluation.references import ALWAYS_ANOMALOUS, REFERENCE_NAMES
from workbench.report.claims import anomalous_auc_rows, predictor_verdicts

CORRECTED = "corrected"
TABLES = ("summary", "margins", "auc", "operating_points")
_SEED = re.compile(r"^(?P<method>.+)_seed(?P<seed>\d+)$")


def method_and_seed(label: str) -> tuple[str, int]:
    """``de5_seed2`` -> ``("de5", 2)``; a label without the suffix is seed 0."""
    match = _SEED.match(label)
    return (match["method"], int(match["seed"])) if match else (label, 0)


def _f3(summary: pl.DataFrame, protocol: str, confidence: float) -> pl.DataFrame:
    rows = summary.filter(
        (pl.col("protocol") == protocol)
        & (pl.col("level") == "all")
        & (pl.col("averaging") == "micro")
        & pl.col("ttf").is_null()
        & (pl.col("confidence") == confidence)
    )
    return rows.select(pl.col("scorer").alias("label"), "f3", "f3_ci_low", "f3_ci_high")


def _margins(margins: pl.DataFrame, protocol: str, confidence: float) -> pl.DataFrame:
    rows = margins.filter(
        (pl.col("protocol") == protocol)
        & (pl.col("level") == "all")
        & pl.col("ttf").is_null()
        & (pl.col("confidence") == confidence)
    )
    return rows.select(
        pl.col("scorer").alias("label"), "f3_margin", "f3_margin_ci_low", "f3_margin_ci_high"
    )


def _aucs(auc: pl.DataFrame, protocol: str) -> pl.DataFrame:
    """label x TTF: the anomalous-negative AUC with its interval (the pooled row where there is
    one; with several benchmarks and none, no row: per-benchmark AUCs do not pool)."""
    rows = anomalous_auc_rows(auc, protocol)
    if rows["benchmark"].n_unique() > 1:  # no pooled row (it is the only benchmark, "all")
        rows = rows.head(0)
    return rows.select(
        pl.col("scorer").alias("label"), "ttf", "auc_roc", "auc_roc_ci_low", "auc_roc_ci_high"
    )


def seed_rows(
    tables: dict[str, pl.DataFrame], confidence: float = 0.999, protocol: str = CORRECTED
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """(one row per method label: method, seed, label, F3, margin and their intervals, the
    verdict; label x TTF: the anomalous-negative AUCs with their intervals)."""
    f3 = _f3(tables["summary"], protocol, confidence)
    if f3.height == 0:
        levels = tables["summary"].filter(pl.col("protocol") == protocol)["confidence"]
        raise ConfigError(
            f"no {protocol} summary row at confidence {confidence:g} (the results have"
            f" {', '.join(f'{c:g}' for c in levels.drop_nulls().unique().sort()) or 'none'})"
        )
    labels = f3.filter(~pl.col("label").is_in(REFERENCE_NAMES))["label"].to_list()
    split = pl.DataFrame(
        [(label, *method_and_seed(label)) for label in labels],
        schema={"label": pl.String, "method": pl.String, "seed": pl.Int64},
        orient="row",
    )
    verdicts = predictor_verdicts(tables, protocol=protocol, confidence=confidence).select(
        pl.col("method").alias("label"), "predictor"
    )
    order = {m: i for i, m in enumerate(STUDY_METHODS)}
    rows = (
        split.join(f3, on="label", how="left")
        .join(_margins(tables["margins"], protocol, confidence), on="label", how="left")
        .join(verdicts, on="label", how="left")
        .with_columns(pl.col("method").replace_strict(order, default=len(order)).alias("_order"))
        .sort("_order", "method", "seed")
        .drop("_order")
    )
    return rows, _aucs(tables["auc"], protocol).filter(pl.col("label").is_in(labels))


def _interval(value: float | None, low: float | None, high: float | None, scale: float) -> str:
    digits = 1 if scale == 100 else 2
    if value is None:
        return "n/a"
    text = f"{value * scale:.{digits}f}"
    if low is None or high is None:
        return text
    return f"{text} [{low * scale:.{digits}f}, {high * scale:.{digits}f}]"


def _span(values: list[float | None], scale: float) -> str:
    defined = [v for v in values if v is not None]
    digits = 1 if scale == 100 else 2
    if not defined:
        return "n/a"
    return f"{min(defined) * scale:.{digits}f}–{max(defined) * scale:.{digits}f}"


def _row(*cells: object) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _auc_of(aucs: pl.DataFrame, label: str, ttf: float) -> dict | None:
    hit = aucs.filter((pl.col("label") == label) & (pl.col("ttf") == ttf))
    return hit.row(0, named=True) if hit.height else None


def per_seed_table(rows: pl.DataFrame, aucs: pl.DataFrame) -> list[str]:
    """Markdown: one row per method label."""
    ttfs = sorted(aucs["ttf"].unique().to_list())
    header = ["method", "seed", "label", "F3 % [95 % CI]", "ΔF3 vs always_anomalous, pp [95 % CI]"]
    header += [f"AUC vs anomalous negatives, TTF {t:g} s [95 % CI]" for t in ttfs]
    lines = [_row(*header, "predictor"), "|" + "---|" * (len(header) + 1)]
    for r in rows.iter_rows(named=True):
        cells = [r["method"], r["seed"], f"`{r['label']}`"]
        cells.append(_interval(r["f3"], r["f3_ci_low"], r["f3_ci_high"], 100))
        cells.append(_interval(r["f3_margin"], r["f3_margin_ci_low"], r["f3_margin_ci_high"], 100))
        for ttf in ttfs:
            a = _auc_of(aucs, r["label"], ttf)
            cells.append("n/a" if a is None else _interval(*(a[c] for c in _AUC_COLUMNS), scale=1))
        cells.append({True: "yes", False: "no"}.get(r["predictor"], "n/a"))
        lines.append(_row(*cells))
    return lines


_AUC_COLUMNS = ("auc_roc", "auc_roc_ci_low", "auc_roc_ci_high")


def spread_table(rows: pl.DataFrame, aucs: pl.DataFrame) -> list[str]:
    """Markdown: per method, the number of seeds and the min–max over them."""
    ttfs = sorted(aucs["ttf"].unique().to_list())
    header = ["method", "seeds", "F3 % min–max", "ΔF3 pp min–max"]
    header += [f"AUC TTF {t:g} s min–max" for t in ttfs]
    lines = [_row(*header, "predictor seeds"), "|" + "---|" * (len(header) + 1)]
    for (method,), group in rows.group_by(["method"], maintain_order=True):
        labels = group["label"].to_list()
        cells = [method, group.height, _span(group["f3"].to_list(), 100)]
        cells.append(_span(group["f3_margin"].to_list(), 100))
        for ttf in ttfs:
            values = [(_auc_of(aucs, label, ttf) or {}).get("auc_roc") for label in labels]
            cells.append(_span(values, 1))
        cells.append(f"{int(group['predictor'].fill_null(False).sum())} of {group.height}")
        lines.append(_row(*cells))
    return lines


def seed_spread_lines(
    tables: dict[str, pl.DataFrame], confidence: float = 0.999, protocol: str = CORRECTED
) -> list[str]:
    """Both tables, the reference's F3 below them."""
    rows, aucs = seed_rows(tables, confidence, protocol)
    reference = _f3(tables["summary"], protocol, confidence).filter(
        pl.col("label") == ALWAYS_ANOMALOUS
    )
    lines = per_seed_table(rows, aucs) + [""] + spread_table(rows, aucs)
    if reference.height:
        r = reference.row(0, named=True)
        f3 = _interval(r["f3"], r["f3_ci_low"], r["f3_ci_high"], 100)
        lines += ["", f"{ALWAYS_ANOMALOUS} at {confidence:g}: F3 {f3} %."]
    return lines


def has_seeds(labels: list[str]) -> bool:
    """Whether some label carries a ``_seed<K>`` suffix."""
    return any(_SEED.match(label) for label in labels)


def main(argv: list[str] | None = None) -> int:
    from workbench.io.tables import read_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--confidence", type=float, default=0.999)
    parser.add_argument("--protocol", default=CORRECTED)
    args = parser.parse_args(argv)
    tables = {name: read_table(args.results, name) for name in TABLES}
    try:
        print("\n".join(seed_spread_lines(tables, args.confidence, args.protocol)))
    except ConfigError as error:
        print(f"seed_spread: {args.results}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
