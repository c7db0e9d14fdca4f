"""Every figure README.md and docs/results/README.md quote, derived from the Parquet tables.

Usage:
    .venv/bin/python scripts/quoted_figures.py [--replication DIR] [--study DIR]
        [--failsafe DIR] [--failsafe-stop DIR] [--failsafe-json FILE ...] [--paper DIR]
        [--check FILE ...]

Each option names a results folder and prints the figures quoted from it, one per line, in the
words of the text:

- ``--replication``: ``workbench replicate icst2024 ../shared/icst2024 --out DIR`` (README,
  "Evaluation, replication and reports");
- ``--study``: the evaluation of the benchmark study, both protocols (``scripts/
  benchmark_study.py``, ``out/study/results``; docs/results/README.md and README "The benchmark
  study"): its ``summary``, ``failures``, ``windows``, ``auc``, ``comparisons``, ``frames`` and
  ``bench_scorers`` tables;
- ``--failsafe-json FILE ...``: outputs of ``study failsafe --json`` (one line each);
- ``--paper``: ``workbench replicate icst2024 ../shared/icst2024 --out DIR``, the rows of the
  paper's own models at confidence 0.999 set beside the study's (docs/results/README.md);
- ``--failsafe`` / ``--failsafe-stop``: ``workbench study failsafe --out DIR`` with
  ``--failsafe slow`` / ``stop`` (their ``failsafe.parquet``).

``--check FILE ...`` exits 1, naming each printed figure that none of the files holds (case,
line breaks and repeated spaces ignored), so that a change of the code that moves a quoted figure
shows up (tests/scripts/test_quoted_figures.py runs it on the shared ICST 2024 traces).
With ``--study``, ``--check`` also applies the claims rule (issue 35; ``workbench/report/
claims.py``): it exits 1 naming each clause of the files that calls a method a predictor
without the verdict of :func:`~workbench.report.claims.predictor_verdicts` on the study's tables
(F3 margin over ``always_anomalous`` with a 95 % interval above 0 at the method's headline level,
or at ``--claims-confidence``, and an anomalous-negative AUC lower bound above 0.5 at every TTF).
Convention: a table row or sentence that holds the word "predictor" and a method's label in
backquotes (```de5```), and no negation ("not", "no", ...), calls that method a predictor; name
methods by their label in backquotes and write a denial in a clause of its own.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import polars as pl

from workbench.evaluation.metrics import DEFINED_PREFIX, defined_exprs, metric_exprs
from workbench.evaluation.protocols import by_protocol

FAITHFUL, CORRECTED = "icst2024", "corrected"
# the moderate-OOD and mutant benchmarks of the replication package (icse20 is extreme OOD)
CHANGED_BENCHMARKS = ("mutants", "ood")


def _read(folder: Path, table: str) -> pl.DataFrame:
    """A results table without the rows of the reference methods: the figures quoted here are
    the methods' (the references are quoted beside them in their own sentences)."""
    from workbench.evaluation.references import REFERENCE_NAMES

    path = folder / f"{table}.parquet"
    if not path.is_file():
        sys.exit(f"{folder}: no {table}.parquet (expected a results folder)")
    df = pl.read_parquet(path)
    for column in ("model", "scorer", "method_a", "method_b"):
        if column in df.columns:
            df = df.filter(~pl.col(column).is_in(REFERENCE_NAMES))
    return df


def short_model(model: str) -> str:
    """``dave2-track1-DE_5`` -> ``DE_5``, ``dave2-p10-track1-mcd_5_S32`` -> ``MCD_S32``."""
    if "mcd" in model:
        return "MCD_" + model.rsplit("_", 1)[-1]
    return model.rsplit("-", 1)[-1]


def _points(value: float) -> str:
    return f"{abs(value) * 100:.0f}"


def conformance_figures(folder: Path) -> list[str]:
    """Thresholds and exact rows against the published results."""
    table = _read(folder, "conformance")
    fps = json.loads((folder / "run.json").read_text())["config"]["fps"]
    per_model = table.filter(pl.col("confidence").is_null()).with_columns(
        pl.col("model").map_elements(short_model, return_dtype=pl.String).alias("short")
    )
    error = table["max_threshold_rel_error"].max()
    rows = " and ".join(
        f"{r['n_exact']} of {r['n_rows']} ({r['short']})"
        for r in per_model.sort("short").iter_rows(named=True)
    )
    worst = per_model["max_recall_difference"].max() * 100
    return [
        f"reproduces every published {fps:g} fps threshold to a relative {error:.1e}",
        f"{rows} published (simulation, TTF) rows exactly",
        f"worst recall difference of a row {worst:.1f} points",
    ]


def _macro_by_confidence(summary: pl.DataFrame) -> pl.DataFrame:
    """Per model, benchmark and confidence: macro recall and F3 (mean over TTF) of each
    protocol and the change corrected - faithful."""
    macro = summary.filter(
        (pl.col("level") == "benchmark")
        & (pl.col("averaging") == "macro")
        & pl.col("ttf").is_null()
    )
    wide = macro.pivot(
        on="protocol", index=["model", "benchmark", "confidence"], values=["recall", "f3"]
    )
    return wide.with_columns(
        (pl.col(f"recall_{CORRECTED}") - pl.col(f"recall_{FAITHFUL}")).alias("delta_recall"),
        (pl.col(f"f3_{CORRECTED}") - pl.col(f"f3_{FAITHFUL}")).alias("delta_f3"),
    )


def _recall_causes(failures: pl.DataFrame) -> pl.DataFrame:
    """Per model and benchmark, over the failures detectable under both protocols: the recall
    lost to judging each failure on its own window (faithful threshold) and then to the
    corrected threshold (the windows are the same frames at the package's 35 fps)."""
    keys = ["model", "simulation", "benchmark", "confidence", "ttf", "failure"]
    faithful = failures.filter(pl.col("protocol") == FAITHFUL).select(
        *keys, pl.col("outcome").alias("faithful"), "window_score", "threshold"
    )
    corrected = failures.filter(pl.col("protocol") == CORRECTED).select(
        *keys, pl.col("outcome").alias("corrected")
    )
    both = faithful.join(corrected, on=keys).filter(
        (pl.col("faithful") != "undetectable") & (pl.col("corrected") != "undetectable")
    )
    own_window = (pl.col("window_score") >= pl.col("threshold")).mean()
    return both.group_by("model", "benchmark").agg(
        (own_window - (pl.col("faithful") == "detected").mean()).alias("accumulation"),
        ((pl.col("corrected") == "detected").mean() - own_window).alias("thresholds"),
    )


def _f3_nominal_alarms_only(summary: pl.DataFrame) -> pl.DataFrame:
    """Per model, benchmark and confidence: the corrected protocol's macro F3 (mean over TTF)
    with the false alarms of the nominal runs only."""
    rows = summary.filter(
        (pl.col("protocol") == CORRECTED)
        & (pl.col("level") == "simulation")
        & pl.col("ttf").is_not_null()
    ).with_columns(pl.col("fp_nominal").alias("fp"), pl.col("tn_nominal").alias("tn"))
    f3 = rows.with_columns(*metric_exprs(), *defined_exprs()).filter(pl.col(DEFINED_PREFIX + "f3"))
    per_sim = f3.group_by("model", "benchmark", "simulation", "confidence").agg(pl.col("f3").mean())
    return per_sim.group_by("model", "benchmark", "confidence").agg(
        pl.col("f3").mean().alias("f3_nominal_only")
    )


def protocol_figures(folder: Path) -> list[str]:
    """What the corrected protocol changes on the mutants and moderate-OOD benchmarks."""
    summary = _read(folder, "summary")
    deltas = _macro_by_confidence(summary).filter(pl.col("benchmark").is_in(CHANGED_BENCHMARKS))
    n_models, n_levels = deltas["model"].n_unique(), deltas["confidence"].n_unique()
    causes = _recall_causes(_read(folder, "failures"))
    mutants = causes.filter(pl.col("benchmark") == "mutants")
    ood = causes.filter(pl.col("benchmark") == "ood")
    by_windows = int((mutants["accumulation"] < mutants["thresholds"]).sum())
    by_thresholds = int((ood["thresholds"] < ood["accumulation"]).sum())
    share = (
        deltas.join(_f3_nominal_alarms_only(summary), on=["model", "benchmark", "confidence"])
        .group_by("model", "benchmark")
        .agg(
            (pl.col("f3_nominal_only") - pl.col(f"f3_{CORRECTED}")).mean().alias("alarms"),
            (-pl.col("delta_f3")).mean().alias("lost"),
        )
        .with_columns((pl.col("alarms") / pl.col("lost")).alias("share"))
    )
    return [
        f"lowers recall by {_points(deltas['delta_recall'].max())} to"
        f" {_points(deltas['delta_recall'].min())} points and F3 by"
        f" {_points(deltas['delta_f3'].max())} to {_points(deltas['delta_f3'].min())} points on"
        f" the mutants and moderate-OOD benchmarks ({n_models} models, {n_levels} confidence"
        " levels; macro over simulations, mean over TTF)",
        f"on the mutants, in {by_windows} of {mutants.height} models, most of the recall lost on"
        " failures detectable under both protocols is lost because a failure is no longer"
        " credited with the windows of earlier failures",
        f"on moderate OOD, in {by_thresholds} of {ood.height} models, most of it is lost to the"
        " higher thresholds of unsmoothed nominal windows",
        f"false alarms on the anomalous runs themselves, which the faithful protocol never"
        f" counts, cost {share['share'].min() * 100:.0f} to {share['share'].max() * 100:.0f} % of"
        " the F3 points lost",
    ]


def _ttf_cells(group: pl.DataFrame) -> list[str]:
    """``precision / recall / F3`` in percent (``-``: undefined) for each TTF of ``group``, in
    order, then for their mean (the row whose ``ttf`` is null)."""
    cells = []
    for ttf in [*sorted(group["ttf"].drop_nulls().to_list()), None]:
        r = group.filter(pl.col("ttf").is_null() if ttf is None else pl.col("ttf") == ttf)
        values = [r[m][0] for m in ("precision", "recall", "f3")]
        cells.append(" / ".join("-" if v is None else f"{v * 100:.0f}" for v in values))
    return cells


def study_rows(summary: pl.DataFrame, confidence: float) -> list[str]:
    """Rows of the table "every anomalous run pooled at ``confidence``" (micro): protocol,
    scorer, then precision / recall / F3 for each TTF and their mean (docs/results/README.md,
    and tables.md through scripts/study_tables.py)."""
    rows = summary.filter(
        (pl.col("level") == "all")
        & (pl.col("averaging") == "micro")
        & (pl.col("confidence") == confidence)
    )
    lines = []
    for (protocol, scorer), group in rows.sort(by_protocol("scorer")).group_by(
        ["protocol", "scorer"], maintain_order=True
    ):
        lines.append(_row(protocol, scorer, *_ttf_cells(group)))
    return lines


# the benchmark study's sets, from the simulation names of campaigns/benchmark.toml (v2) and
# campaigns/benchmark-v3.toml (v3 adds `sensor`); a table lists the sets its results have, so
# that v2 results print as they did
STUDY_SETS = (
    ("ramp-", "ramped OOD"),
    ("fixed-", "fixed moderate OOD"),
    ("grip-", "grip"),
    ("mutant-", "mutants"),
    ("sensor-", "camera, lens, road and timing faults"),
)
# the paper's four methods, compared with each other (the sweep's scorers and the other seeds'
# labels are not), then v3's single-pass predictors under their default labels (and scorer
# names): the comparisons list the pairs present in the results only
STUDY_METHODS = (
    "de5", "mcd_s32", "selforacle", "thirdeye_avg", "thirdeye_avg_grad",
    "laplace", "knn20", "feature_knn", "mahalanobis", "feature_mahalanobis", "metamorphic",
)  # fmt: skip


def _num(value: float | None, digits: int) -> str:
    """``value`` with ``digits`` decimals; ``-`` when undefined (a method that never alarms)."""
    return "-" if value is None else f"{value:.{digits}f}"


def _row(*cells: object) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def present_sets(simulations: pl.Series) -> list[tuple[str, str]]:
    """The (prefix, name) of each of :data:`STUDY_SETS` that some simulation belongs to."""
    names = simulations.drop_nulls().unique()
    return [(p, n) for p, n in STUDY_SETS if names.str.starts_with(p).any()]


def _detected_per_set(
    failures: pl.DataFrame, confidence: float, sets: list[tuple[str, str]]
) -> list[str]:
    """Rows: per set of ``sets``, the detectable failures at TTF 1 s and those each scorer
    detects."""
    rows = failures.filter(
        (pl.col("protocol") == CORRECTED)
        & (pl.col("confidence") == confidence)
        & (pl.col("ttf") == 1.0)
        & (pl.col("outcome") != "undetectable")
    )
    scorers = sorted(rows["scorer"].unique().to_list())
    lines = [_row("set", "detectable", *scorers), "|---" * (len(scorers) + 2) + "|"]
    for prefix, name in sets:
        part = rows.filter(pl.col("simulation").str.starts_with(prefix))
        found = dict(
            part.group_by("scorer").agg((pl.col("outcome") == "detected").sum()).iter_rows()
        )
        detectable = part.filter(pl.col("scorer") == scorers[0]).height if scorers else 0
        lines.append(_row(name, detectable, *[found.get(s, 0) for s in scorers]))
    return lines


def _best_figures(summary: pl.DataFrame) -> list[str]:
    """Rows: each scorer's best confidence level (highest F3, every run pooled, mean over TTF)."""
    from workbench.evaluation.headlines import best_confidence

    best = best_confidence(summary, ["protocol", "scorer"], averaging="micro")
    return [
        _row(r["protocol"], r["scorer"], f"{r['confidence']:g}", f"{r['f3'] * 100:.0f}")
        for r in best.sort(by_protocol("scorer")).iter_rows(named=True)
    ]


def _auc_figures(auc: pl.DataFrame) -> list[str]:
    """Rows: window-level AUC-ROC and AUC-PR of every scorer at TTF 1 s and 3 s."""
    rows = auc.filter((pl.col("level") == "window") & pl.col("ttf").is_in([1.0, 3.0]))
    lines = []
    for (protocol, scorer), group in rows.sort(by_protocol("scorer")).group_by(
        ["protocol", "scorer"], maintain_order=True
    ):
        g = group.sort("ttf")
        roc = " / ".join(f"{v:.2f}" for v in g["auc_roc"])
        pr = " / ".join(f"{v:.2f}" for v in g["auc_pr"])
        lines.append(_row(protocol, scorer, roc, pr))
    return lines


def study_figures(folder: Path, confidence: float = 0.999) -> list[str]:
    """The benchmark study's figures (docs/results/README.md), as Markdown table rows."""
    summary, failures = _read(folder, "summary"), _read(folder, "failures")
    sets = present_sets(summary["simulation"])
    lines = study_rows(summary, confidence) + _detected_per_set(failures, confidence, sets)
    lines += _best_figures(summary) + _auc_figures(_read(folder, "auc"))
    lines += _comparison_figures(_read(folder, "comparisons"), confidence)
    lines += _intensity_figures(folder, summary)
    if (folder / "bench_scorers.parquet").is_file():
        lines += _cost_figures(_read(folder, "bench_scorers"))
    return lines + _anomalous_alarm_figures(folder, confidence)


def _pair_of_methods() -> pl.Expr:
    return pl.col("method_a").is_in(STUDY_METHODS) & pl.col("method_b").is_in(STUDY_METHODS)


def _comparison_figures(comparisons: pl.DataFrame, confidence: float) -> list[str]:
    """Rows: the paired Wilcoxon over simulations and the sign-flip test over condition
    families at ``confidence`` (Holm-adjusted p, A12 magnitude), every run pooled, both
    protocols, the paper's methods."""
    rows = comparisons.filter(
        (pl.col("benchmark") == "all") & _pair_of_methods() & (pl.col("confidence") == confidence)
    )
    lines = []
    for test, name in (
        ("wilcoxon", "Wilcoxon"),
        ("sign_flip", "sign flip"),
        ("mann_whitney", "Mann-Whitney"),
    ):
        part = rows.filter(pl.col("test") == test)
        for r in part.sort(by_protocol("method_a", "method_b")).iter_rows(named=True):
            p = r.get("p_holm", r["p_value"])
            p_value = "undefined" if p is None else f"{p:.2g}"
            pair = f"{r['method_a']} vs {r['method_b']}"
            f3 = " vs ".join(
                "-" if v is None else f"{v * 100:.0f}" for v in (r["mean_f3_a"], r["mean_f3_b"])
            )
            label = f"{name} {confidence:g}"
            lines.append(_row(label, r["protocol"], pair, f3, p_value, r["effect_size"]))
    return lines


def _intensity_figures(folder: Path, summary: pl.DataFrame) -> list[str]:
    """Rows per method, over the ramped runs: alarmed before the first failure, median
    intensities at the first alarm and failure."""
    from workbench.report import sections
    from workbench.report import tables as rt

    tables = {name: _read(folder, name) for name in ("frames", "windows", "thresholds")}
    best = rt.best_confidence(summary)
    rows = sections.intensity_rows(tables["frames"], tables["windows"], tables["thresholds"], best)
    if rows.height == 0:
        return []
    return [
        _row(
            r["method"],
            f"{r['alarm_before_failure']} of {r['with_failure']}",
            _num(r["intensity_alarm_p50"], 2),
            _num(r["intensity_failure_p50"], 2),
            _num(r["lead_s_p50"], 1),
        )
        for r in sections.intensity_table(rows).iter_rows(named=True)
    ]


def _cost_figures(bench: pl.DataFrame) -> list[str]:
    """Rows: median ms per frame at batch 1 and 64, and peak memory, of each benchmarked case."""
    lines = []
    for (case,), group in bench.group_by(["case"], maintain_order=True):
        ms = {r["batch"]: r["ms_per_frame"] for r in group.iter_rows(named=True)}
        cells = [f"{ms[b]:.1f}" for b in sorted(ms)]
        lines.append(_row(case, *cells, f"{group['peak_rss_mb'].max():.0f}"))
    return lines


def _anomalous_alarm_figures(folder: Path, confidence: float) -> list[str]:
    """Rows: windows of the anomalous runs, away from failures, in which a scorer alarms."""
    windows = _read(folder, "windows").filter(
        pl.col("eligible") & (pl.col("protocol") == CORRECTED)
    )
    thresholds = _read(folder, "thresholds").filter(
        (pl.col("protocol") == CORRECTED) & (pl.col("confidence") == confidence)
    )
    alarms = (
        windows.join(
            thresholds.select("scorer", "benchmark", "threshold"), on=["scorer", "benchmark"]
        )
        .filter(pl.col("value") > pl.col("threshold"))
        .group_by("scorer")
        .agg(pl.len().alias("alarms"))
    )
    totals = windows.group_by("scorer").agg(pl.len().alias("windows"))
    table = totals.join(alarms, on="scorer", how="left").fill_null(0).sort("scorer")
    return [_row(scorer, n, total) for scorer, total, n in table.iter_rows()]


def failsafe_figures(folder: Path, arm: str) -> list[str]:
    """One line per role of a fail-safe study (``failsafe.parquet``)."""
    table = _read(folder, "failsafe")
    lines = []
    for (role,), group in table.group_by(["role"], maintain_order=True):
        lines.append(
            f"{arm}, {role}: {group.height} runs, failures {group['failures_without'].sum()}"
            f" without and {group['failures_with'].sum()} with, {group['prevented'].sum()}"
            f" prevented, {group['interventions'].sum()} interventions,"
            f" {group['intervention_s'].sum():.0f} s engaged, monitor latency"
            f" {group['latency_ms_p50'].median():.1f} / {group['latency_ms_p99'].max():.1f} ms"
        )
    return lines


def paper_figures(folder: Path, confidence: float = 0.999) -> list[str]:
    """The paper's own traces (``replicate icst2024``), both protocols, at ``confidence``: one
    table row per protocol, benchmark and model, precision / recall / F3 for each TTF and their
    mean (micro), in the shape of the study's rows (docs/results/README.md)."""
    summary = _read(folder, "summary").filter(
        (pl.col("level") == "benchmark")
        & (pl.col("averaging") == "micro")
        & (pl.col("confidence") == confidence)
    )
    lines = []
    keys = ["protocol", "benchmark", "model"]
    order = summary.with_columns(
        pl.col("model").map_elements(short_model, return_dtype=pl.String).alias("short")
    ).sort(by_protocol("benchmark", "short"))
    for (protocol, benchmark, model), group in order.group_by(keys, maintain_order=True):
        lines.append(_row(protocol, benchmark, short_model(model), *_ttf_cells(group)))
    return lines


def failsafe_json_figures(path: Path) -> list[str]:
    """The row of a ``study failsafe --json`` output in the report's fail-safe table."""
    from workbench.pipeline.report import read_failsafe_summary
    from workbench.report.sections import failsafe_cells

    return [_row(*failsafe_cells(read_failsafe_summary(path)))]


def _normalised(text: str) -> str:
    return re.sub(r"\s+", " ", text.replace("`", "")).lower()


def missing_from(lines: list[str], files: list[Path]) -> list[str]:
    """The lines that none of ``files`` holds (case, whitespace and backquotes ignored)."""
    texts = [_normalised(f.read_text()) for f in files]
    return [line for line in lines if not any(_normalised(line) in t for t in texts)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replication", type=Path)
    parser.add_argument("--study", type=Path)
    parser.add_argument("--failsafe", type=Path)
    parser.add_argument("--failsafe-stop", type=Path)
    parser.add_argument("--failsafe-json", type=Path, nargs="+", default=[])
    parser.add_argument("--paper", type=Path)
    parser.add_argument("--check", type=Path, nargs="+", default=[])
    parser.add_argument("--claims-confidence", type=float, default=None)
    args = parser.parse_args(argv)
    lines: list[str] = []
    if args.replication:
        lines += conformance_figures(args.replication) + protocol_figures(args.replication)
    if args.study:
        lines += study_figures(args.study)
    if args.failsafe:
        lines += failsafe_figures(args.failsafe, "slow")
    if args.failsafe_stop:
        lines += failsafe_figures(args.failsafe_stop, "stop")
    if args.paper:
        lines += paper_figures(args.paper)
    for path in args.failsafe_json:
        lines += failsafe_json_figures(path)
    print("\n".join(lines))
    missing = missing_from(lines, args.check) if args.check else []
    for line in missing:
        print(f"not quoted in {', '.join(map(str, args.check))}: {line}", file=sys.stderr)
    claims = unsupported(args.study, args.check, args.claims_confidence) if args.study else []
    for line in claims:
        print(f"unsupported claim: {line}", file=sys.stderr)
    return 1 if missing or claims else 0


def unsupported(study: Path, files: list[Path], confidence: float | None) -> list[str]:
    """The clauses of ``files`` that call a method a predictor without the study's verdict."""
    from workbench.report.claims import predictor_verdicts, unsupported_claims

    if not files:
        return []
    verdicts = predictor_verdicts(study, confidence=confidence)
    return [m for f in files for m in unsupported_claims(f.read_text(), verdicts, str(f))]


if __name__ == "__main__":
    sys.exit(main())
