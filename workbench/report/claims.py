"""The claims rule (issue 35, item 6): which methods the text may call failure predictors, and
the sentences of a Markdown text that call a method one without the evidence.

A method is a **predictor** when both hold, under one protocol (the corrected one by default):

- its F3 beats ``always_anomalous``: the ``margins`` row (every benchmark pooled, mean over TTF)
  has a 95 % interval with its lower bound above 0;
- its window AUC-ROC against anomalous negatives (``auc``, level ``window_anomalous``) has a
  95 % lower bound above 0.5 at **every** TTF evaluated: the claim names no horizon, so it must
  hold at each one the study evaluates (and a mean of AUCs has no interval in the tables). The
  pooled row (``benchmark == "all"``) is used where the table has one, else every benchmark's.

The F3 margin is read at each method's headline level, the one the report's answer uses (out of
sample where the evaluation has operating points, :func:`workbench.report.tables.headline_points`),
or at a fixed ``confidence``. No interval (``--bootstrap 0``), no row: not a predictor.

Textual convention (:func:`unsupported_claims`): a *clause* is a table row, or a sentence of a
paragraph or list item (split after ``.``, ``!``, ``?`` or ``;`` followed by a space); fenced
code is skipped.
A clause calls a method a predictor when it holds the word ``predictor`` (or ``predictors``, any
case) and the method's label in backquotes (```de5```), and no negation (:data:`NEGATIONS`).
Every label so named that is not a reference must have the verdict. So: name methods by their
label in backquotes, and write a denial in a clause of its own ("`mcd_s32` is not a predictor").
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import polars as pl

from workbench.evaluation.hard_negatives import ANOMALOUS_LEVEL
from workbench.evaluation.references import REFERENCE_NAMES
from workbench.evaluation.threshold_free import POOLED_BENCHMARK as POOLED
from workbench.report import tables as rt

CORRECTED = "corrected"
NEGATIONS = (
    "not", "no", "never", "none", "neither", "nor", "without", "cannot", "fails", "isn't",
    "aren't", "doesn't", "don't", "unsupported",
)  # fmt: skip
VERDICT_SCHEMA = {
    "method": pl.String,
    "confidence": pl.Float64,
    "f3_margin": pl.Float64,
    "f3_margin_ci_low": pl.Float64,
    "f3_margin_ci_high": pl.Float64,
    "auc_ci_low_min": pl.Float64,
    "beats_reference": pl.Boolean,
    "auc_above_chance": pl.Boolean,
    "predictor": pl.Boolean,
}


def _tables(results: Path | Mapping[str, pl.DataFrame]) -> Mapping[str, pl.DataFrame]:
    if not isinstance(results, Path):
        return results
    from workbench.io.tables import read_table

    tables = {n: read_table(results, n) for n in ("summary", "margins", "auc")}
    # results without operating points: the headline level is the in-sample best one
    if (results / "operating_points.parquet").is_file():
        tables["operating_points"] = read_table(results, "operating_points")
    return tables


AUC_CI = ("auc_roc_ci_low", "auc_roc_ci_high")


def anomalous_auc_rows(auc: pl.DataFrame, protocol: str = CORRECTED) -> pl.DataFrame:
    """The window AUC-ROC rows against anomalous negatives of ``protocol``, with a ``method``
    column and the interval columns (null in results without intervals): the pooled ``all``
    rows where the evaluation pooled several benchmarks, else every benchmark's."""
    rows = rt.with_method(auc).filter(
        (pl.col("level") == ANOMALOUS_LEVEL) & (pl.col("protocol") == protocol)
    )
    missing = [c for c in AUC_CI if c not in rows.columns]
    rows = rows.with_columns(pl.lit(None, dtype=pl.Float64).alias(c) for c in missing)
    pooled = rows.filter(pl.col("benchmark") == POOLED)
    return pooled if pooled.height else rows


def anomalous_auc_bounds(auc: pl.DataFrame, protocol: str = CORRECTED) -> pl.DataFrame:
    """Per method: the smallest 95 % lower bound of its window AUC-ROC against anomalous
    negatives over TTFs (and benchmarks, unless the pooled ``all`` row is there), ``auc_ci_low_min``
    (null when some row has no interval)."""
    rows = anomalous_auc_rows(auc, protocol)
    return rows.group_by("method").agg(
        pl.when(pl.col("auc_roc_ci_low").null_count() == 0)
        .then(pl.col("auc_roc_ci_low").min())
        .alias("auc_ci_low_min")
    )


def predictor_verdicts(
    results: Path | Mapping[str, pl.DataFrame],
    *,
    protocol: str = CORRECTED,
    confidence: float | None = None,
) -> pl.DataFrame:
    """Per method (references left out): the claims rule's verdict and its evidence
    (:data:`VERDICT_SCHEMA`). ``results``: a ``workbench evaluate`` folder or its tables;
    ``confidence``: the level of the F3 margin (None: each method's headline level)."""
    tables = _tables(results)
    summary, margins = tables["summary"], tables["margins"]
    if confidence is None:
        levels = rt.headline_points(summary, tables.get("operating_points"))
        levels = levels.filter(pl.col("protocol") == protocol).select("method", "confidence")
    else:
        methods = rt.with_method(summary).filter(pl.col("protocol") == protocol)["method"]
        levels = pl.DataFrame(
            {"method": methods.unique().sort(), "confidence": confidence},
            schema={"method": pl.String, "confidence": pl.Float64},
        )
    levels = levels.filter(~pl.col("method").is_in(REFERENCE_NAMES))
    margin = rt.with_method(margins).filter(
        (pl.col("protocol") == protocol) & (pl.col("level") == "all") & pl.col("ttf").is_null()
    )
    keys = ["f3_margin", "f3_margin_ci_low", "f3_margin_ci_high"]
    verdicts = levels.join(
        margin.select("method", "confidence", *keys), on=["method", "confidence"], how="left"
    ).join(anomalous_auc_bounds(tables["auc"], protocol), on="method", how="left")
    beats = (pl.col("f3_margin_ci_low") > 0).fill_null(False)
    above = (pl.col("auc_ci_low_min") > 0.5).fill_null(False)
    return (
        verdicts.with_columns(beats.alias("beats_reference"), above.alias("auc_above_chance"))
        .with_columns((pl.col("beats_reference") & pl.col("auc_above_chance")).alias("predictor"))
        .select(list(VERDICT_SCHEMA))
        .cast(VERDICT_SCHEMA)
        .sort("method")
    )


_WORD = re.compile(r"\bpredictors?\b", re.IGNORECASE)
_LABEL = re.compile(r"`([A-Za-z0-9_.\-]+)`")
_SENTENCE_END = re.compile(r"(?<=[.!?;])\s+")
_ITEM = re.compile(r"^([-*+]|\d+\.)\s")


def clauses(text: str) -> list[tuple[int, str]]:
    """(line number, clause) of a Markdown text: each table row, each sentence of a paragraph
    or list item (numbered by its first line); fenced code blocks left out."""
    out: list[tuple[int, str]] = []
    paragraph: list[str] = []
    start, fenced = 0, False

    def flush() -> None:
        if paragraph:
            out.extend((start, s) for s in _SENTENCE_END.split(" ".join(paragraph)) if s)
            paragraph.clear()

    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("```"):
            flush()
            fenced = not fenced
        elif fenced:
            continue
        elif stripped.startswith("|"):
            flush()
            out.append((number, stripped))
        elif not stripped or stripped.startswith("#"):
            flush()
        else:
            if _ITEM.match(stripped):  # a list item starts a paragraph of its own
                flush()
            if not paragraph:
                start = number
            paragraph.append(stripped)
    flush()
    return out


def _negated(clause: str) -> bool:
    words = set(re.findall(r"[a-z']+", clause.lower()))
    return any(n in words for n in NEGATIONS)


def unsupported_claims(text: str, verdicts: pl.DataFrame, where: str = "text") -> list[str]:
    """One message per method a clause of ``text`` calls a predictor without the verdict
    (:func:`predictor_verdicts`), naming ``where`` and the line."""
    supported = dict(zip(verdicts["method"], verdicts["predictor"], strict=True))
    messages = []
    for line, clause in clauses(text):
        if not _WORD.search(clause) or _negated(clause):
            continue
        for label in dict.fromkeys(_LABEL.findall(clause)):
            if label in REFERENCE_NAMES or supported.get(label):
                continue
            why = (
                "no verdict: not a method of these results"
                if label not in supported
                else (_evidence(verdicts.filter(pl.col("method") == label).row(0, named=True)))
            )
            messages.append(f"{where}:{line}: `{label}` called a predictor, but {why}")
    return messages


def _evidence(r: dict) -> str:
    def num(v: float | None, scale: float = 1.0) -> str:
        return "n/a" if v is None else f"{v * scale:.2f}"

    margin = (
        f"ΔF3 {num(r['f3_margin'], 100)} pp [{num(r['f3_margin_ci_low'], 100)},"
        f" {num(r['f3_margin_ci_high'], 100)}] at {num(r['confidence'])}"
    )
    return (
        f"{margin} (beats always_anomalous: {r['beats_reference']}), smallest AUC lower bound"
        f" {num(r['auc_ci_low_min'])} (above 0.5: {r['auc_above_chance']})"
    )
