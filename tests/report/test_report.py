"""The report's tables and documents, from result tables only."""

from __future__ import annotations

import base64

import numpy as np
import polars as pl
import pytest

from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.io.tables import write_results
from workbench.pipeline.report import ReportOptions, write_report
from workbench.report import tables as rt
from workbench.report.render import build_report, to_html, to_markdown


def _frames(name, scores, role="anomalous", onsets=(), fps=10.0):
    n = len(next(iter(scores.values())))
    off = np.zeros(n, dtype=bool)
    for o in onsets:
        off[o] = True
    return pl.DataFrame(
        {
            "simulation": [name] * n,
            "benchmark": ["b"] * n,
            "role": [role] * n,
            "frame": np.arange(n),
            "t_ns": (np.arange(n) * 1e9 / fps).astype(np.int64),
            "off_track": off,
            **{f"score:{k}": v for k, v in scores.items()},
        }
    )


@pytest.fixture(scope="module")
def results():
    rng = np.random.default_rng(0)
    parts = [
        _frames("nom", {"x": rng.gamma(4, 0.25, 200), "y": rng.gamma(4, 0.25, 200)}, role="nominal")
    ]
    for k in range(3):
        parts.append(
            _frames(
                f"a{k}",
                {"x": rng.gamma(4, 0.25, 120) + 3.0, "y": rng.gamma(4, 0.25, 120)},
                onsets=[50, 100],
            )
        )
    frames = pl.concat(parts)
    tables = {}
    for protocol in ("icst2024", "workbench"):
        r = evaluate_frames(
            frames,
            EvaluationConfig(
                protocol=protocol,
                fps=10 if protocol == "icst2024" else None,
                confidences=(0.9, 0.99),
            ),
        )
        for name, df in r.tables().items():
            tables.setdefault(name, []).append(df)
    tables = {k: pl.concat(v, how="diagonal_relaxed") for k, v in tables.items()}
    tables["frames"] = r.frames
    return tables


def test_table_one_uses_each_methods_best_confidence(results):
    best = rt.best_confidence(results["summary"])
    assert best.height == 4  # 2 protocols x 2 scorers
    t1 = rt.table_one(results["summary"])
    assert {"Pr@1", "Re@1", "F3@1", "F3@avg"} <= set(t1.columns)
    assert t1["benchmark"].to_list()[-1] == "all"
    x = t1.filter(
        (pl.col("method") == "x")
        & (pl.col("benchmark") == "all")
        & (pl.col("protocol") == "corrected")
    )
    summary = results["summary"].filter(
        (pl.col("level") == "all")
        & (pl.col("averaging") == "micro")
        & pl.col("ttf").is_null()
        & (pl.col("scorer") == "x")
        & (pl.col("protocol") == "corrected")
        & (pl.col("confidence") == x["confidence"][0])
    )
    assert x["F3@avg"][0] == pytest.approx(round(summary["f3"][0] * 100, 1))


def test_protocol_deltas_need_both_protocols(results):
    d = rt.protocol_deltas(results["summary"])
    assert set(d["method"]) == {"x", "y"} and "ΔF3" in d.columns
    assert (
        rt.protocol_deltas(results["summary"].filter(pl.col("protocol") == "corrected")).height == 0
    )


def test_documents_embed_and_link_the_figures(results):
    report = build_report(
        results,
        {
            "command": "evaluate",
            "config": {"confidences": [0.9, 0.99], "ttfs": [1, 2, 3], "aggregation": "max"},
        },
        max_timelines=2,
    )
    html = to_html(report)
    md = to_markdown(report, "figs")
    names = list(report.figures())
    assert "f3_confidence" in names and sum(n.startswith("timeline_") for n in names) == 2
    assert html.count("data:image/png;base64,") == len(names)
    png = base64.b64decode(html.split("data:image/png;base64,")[1].split("'")[0])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert "(figs/f3_confidence.png)" in md and "Showing 2 of" in md
    assert "sign_flip" in md and "p Holm" in md and "| protocol | method |" in md


def _timelines(results, cap):
    report = build_report(results, {"command": "evaluate", "config": {}}, max_timelines=cap)
    drawn = [name for name in report.figures() if name.startswith("timeline_")]
    return drawn, to_markdown(report, "figs")


def test_the_timeline_cap_covers_every_simulation_first_then_every_method(results):
    # 3 anomalous simulations x 2 methods
    drawn, md = _timelines(results, 4)
    assert len(drawn) == 4 and "Showing 4 of 6 timelines" in md
    assert all(f"a{k}, " in md for k in range(3))
    drawn, md = _timelines(results, 100)  # raising the cap draws them all, and says nothing
    assert len(drawn) == 6 and "Showing" not in md
    for k in range(3):
        assert f"a{k}, x:" in md and f"a{k}, y:" in md


def test_write_report_from_a_results_folder(tmp_path, results):
    write_results(tmp_path, results, {"command": "evaluate", "config": {}})
    out = write_report(tmp_path, ReportOptions(max_timelines=0))
    assert out.html.is_file() and out.markdown.is_file()
    assert not any(p.name.startswith("timeline") for p in out.figures)


def test_table_cells_keep_confidence_levels_apart():
    from workbench.report.render import _fmt

    assert [_fmt(c) for c in (0.95, 0.999, 0.9999, 0.99999)] == [
        "0.95",
        "0.999",
        "0.9999",
        "0.99999",
    ]
    assert (_fmt(16.2), _fmt(100.0), _fmt(0.0004321), _fmt(None)) == (
        "16.2",
        "100",
        "0.0004321",
        "",
    )


def test_report_of_tables_written_before_the_protocol_rename(tmp_path, results):
    old = {
        name: df.with_columns(pl.col("protocol").replace({"corrected": "workbench"}))
        if "protocol" in df.columns
        else df
        for name, df in results.items()
    }
    write_results(tmp_path, old, {"command": "evaluate", "config": {}})
    md = write_report(tmp_path, ReportOptions(max_timelines=1)).markdown.read_text()
    assert "Corrected against faithful protocol" in md and "| Re corrected |" in md
    assert "| corrected | x |" in md and "workbench" not in md


def test_the_forest_plot_comes_first_and_the_headline_has_intervals(tmp_path):
    from workbench.evaluation.uncertainty import BootstrapConfig

    rng = np.random.default_rng(2)
    parts = [_frames("nom", {"x": rng.gamma(4, 0.25, 300)}, role="nominal")]
    for k in range(4):
        scores = rng.gamma(4, 0.25, 200)
        scores[40:50] += 4.0 * (k % 2)
        parts.append(
            _frames(f"a{k}", {"x": scores}, onsets=[60, 150]).with_columns(
                pl.lit(f"c{k % 2}").alias("condition")
            )
        )
    frames = pl.concat(parts, how="diagonal_relaxed")
    result = evaluate_frames(
        frames,
        EvaluationConfig(confidences=(0.9, 0.99)),
        bootstrap=BootstrapConfig(n=200),
        references=("always_anomalous",),
    )
    tables = {**result.tables(), "frames": result.frames}
    run = {"command": "evaluate", "bootstrap": {"n": 200, "seed": 0, "cluster_by": "family"}}
    report = build_report(tables, run, max_timelines=1)
    assert next(iter(report.figures())) == "forest"
    points = rt.headline_points(result.summary, result.operating_points)
    row = points.row(0, named=True)
    assert row["choice"] == "out_of_sample" and row["f3_ci_low"] <= row["f3"] <= row["f3_ci_high"]
    headline = rt.headline_table(points, result.margins, result.operating_points)
    cell = headline["F3 [95 % CI]"][0]
    assert cell == (
        f"{round(row['f3'] * 100, 1)} [{round(row['f3_ci_low'] * 100, 1)},"
        f" {round(row['f3_ci_high'] * 100, 1)}]"
    )
    assert "F3 in sample" in headline.columns
    # the reference sits beside the method, told apart by kind; the method has its margin
    kinds = dict(zip(headline["method"], headline["kind"], strict=True))
    assert kinds == {"always_anomalous": "reference", "x": "method"}
    margin = headline.filter(pl.col("method") == "x")["ΔF3 vs reference"][0]
    assert margin is not None and "[" in margin
    # the written report reads the operating points back from the results folder
    write_results(tmp_path / "r", tables, run)
    md = (write_report(tmp_path / "r", ReportOptions(max_timelines=1)).markdown).read_text()
    assert "| out_of_sample |" in md and "F3 out of sample" in md
