"""workbench.report.claims: the predictor verdicts of a study's tables and the sentences of a text
that call a method a predictor without them."""

from __future__ import annotations

import polars as pl
import pytest

from tests.report.study_factories import study_frames, write_study
from workbench.report.claims import clauses, predictor_verdicts, unsupported_claims


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return write_study(tmp_path_factory.mktemp("claims") / "results")


def test_the_predictor_is_one_and_the_condition_detector_is_not(results):
    verdicts = predictor_verdicts(results, confidence=0.999)
    by = {r["method"]: r for r in verdicts.iter_rows(named=True)}
    assert set(by) == {"de5", "de5_seed1", "mcd_s32"}  # the reference is no method
    assert by["de5"]["predictor"] and by["de5"]["f3_margin_ci_low"] > 0
    assert by["de5"]["auc_ci_low_min"] > 0.5
    # mcd_s32 alarms on every anomalous window like always_anomalous: no margin, AUC ~ chance
    assert not by["mcd_s32"]["beats_reference"] and not by["mcd_s32"]["predictor"]
    assert by["mcd_s32"]["f3_margin"] == pytest.approx(0.0)
    # the headline level (out of sample) gives the same verdicts here
    assert predictor_verdicts(results)["predictor"].to_list() == verdicts["predictor"].to_list()


def test_both_conditions_are_needed_and_a_missing_interval_is_no_verdict(results):
    from workbench.io.tables import read_table

    tables = {n: read_table(results, n) for n in ("summary", "margins", "auc", "operating_points")}
    low_auc = tables["auc"].with_columns(
        pl.when(pl.col("scorer") == "de5").then(0.49).otherwise(pl.col("auc_roc_ci_low"))
        .alias("auc_roc_ci_low")
    )  # fmt: skip
    verdict = predictor_verdicts({**tables, "auc": low_auc}, confidence=0.999)
    de5 = verdict.filter(pl.col("method") == "de5").row(0, named=True)
    assert de5["beats_reference"] and not de5["auc_above_chance"] and not de5["predictor"]
    assert verdict.filter(pl.col("method") == "de5_seed1")["predictor"].to_list() == [True]
    no_ci = tables["margins"].with_columns(pl.lit(None, dtype=pl.Float64).alias("f3_margin_ci_low"))
    verdict = predictor_verdicts({**tables, "margins": no_ci}, confidence=0.999)
    assert not verdict["predictor"].any()


def test_a_pooled_auc_row_is_read_instead_of_the_benchmarks(results):
    from workbench.io.tables import read_table

    tables = {n: read_table(results, n) for n in ("summary", "margins", "auc", "operating_points")}
    # a second benchmark at chance and a pooled row above it: the pooled row decides
    auc = tables["auc"].filter(pl.col("scorer") == "de5")
    low = pl.col("auc_roc_ci_low")
    other = auc.with_columns(pl.lit("other").alias("benchmark"), low.clip(upper_bound=0.3))
    pooled = auc.with_columns(pl.lit("all").alias("benchmark"), low.clip(upper_bound=0.7))
    verdict = predictor_verdicts({**tables, "auc": pl.concat([other, pooled])}, confidence=0.999)
    de5 = verdict.filter(pl.col("method") == "de5").row(0, named=True)
    assert de5["auc_ci_low_min"] == pytest.approx(0.7)
    verdict = predictor_verdicts({**tables, "auc": pl.concat([auc, other])}, confidence=0.999)
    assert verdict.filter(pl.col("method") == "de5")["auc_ci_low_min"][0] == pytest.approx(0.3)


def test_clauses_split_sentences_and_rows_and_skip_code():
    text = (
        "# Title with predictor `x`\n\nFirst `a` is fine. Then 0.999 stays; a predictor `b`\n"
        "continues here.\n\n```\n`c` is a predictor\n```\n| `d` | predictor |\n"
        "- `e` is a predictor\n- `f`\n  is not\n"
    )
    assert clauses(text) == [
        (3, "First `a` is fine."),
        (3, "Then 0.999 stays;"),
        (3, "a predictor `b` continues here."),
        (9, "| `d` | predictor |"),
        (10, "- `e` is a predictor"),
        (11, "- `f` is not"),
    ]


def test_only_unsupported_positive_claims_fail():
    verdicts = pl.DataFrame(
        {"method": ["de5", "mcd_s32"], "predictor": [True, False]}
        | {c: [None, None] for c in ("confidence", "f3_margin", "f3_margin_ci_low",
                                     "f3_margin_ci_high", "auc_ci_low_min")}
        | {"beats_reference": [True, False], "auc_above_chance": [True, False]}
    )  # fmt: skip
    text = (
        "`de5` is a failure predictor. `mcd_s32` is not a predictor.\n"
        "Beside `always_anomalous`, `mcd_s32` is a predictor too.\n\n"
        "| `selforacle` | Predictor |\n| `mcd_s32` | 0.5 | fast |\n"
    )
    messages = unsupported_claims(text, verdicts, where="README.md")
    assert len(messages) == 2
    assert messages[0].startswith("README.md:1: `mcd_s32` called a predictor, but ΔF3 n/a")
    assert messages[1] == (
        "README.md:4: `selforacle` called a predictor, but no verdict: not a method of these"
        " results"
    )


def test_a_v3_study_with_a_single_pass_label_gets_its_verdict(tmp_path):
    results = write_study(tmp_path / "r", study_frames(single_pass=True), bootstrap=50)
    verdicts = predictor_verdicts(results, confidence=0.999)
    assert verdicts.filter(pl.col("method") == "laplace")["predictor"].to_list() == [True]


def test_results_without_operating_points_use_the_in_sample_level(results, tmp_path):
    import shutil

    older = tmp_path / "older"
    shutil.copytree(results, older)
    (older / "operating_points.parquet").unlink()
    verdicts = predictor_verdicts(older)
    assert verdicts.filter(pl.col("method") == "de5")["predictor"].to_list() == [True]
