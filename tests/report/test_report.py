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
    # one benchmark: its rows are the pooled ones, shown once (no "all" row repeating them)
    assert set(t1["benchmark"]) == {"b"}
    x = t1.filter(
        (pl.col("method") == "x")
        & (pl.col("benchmark") == "b")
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


def test_the_gallery_draws_each_methods_telling_runs_and_respects_the_cap(results):
    # 3 failing anomalous simulations x 2 methods; no failure-free run: at most two per method
    drawn, md = _timelines(results, 100)
    assert 2 <= len(drawn) <= 4 and "Showing" not in md
    assert "failing run warned earliest" in md or "failing run warned latest" in md
    drawn, md = _timelines(results, 1)
    assert len(drawn) == 1 and "Showing 1 of" in md


def _alarm_row(sim, failures, first_alarm_s, alarm_windows, **kw):
    row = {
        "protocol": "corrected",
        "scorer": "m",
        "kind": "method",
        "benchmark": "b",
        "simulation": sim,
        "role": "anomalous",
        "confidence": 0.99,
        "failures": failures,
        "alarmed": alarm_windows > 0,
        "alarm_windows": alarm_windows,
        "first_alarm_s": first_alarm_s,
    }
    return {**row, **kw}


def test_gallery_picks_by_hand():
    from workbench.report.timelines import gallery_picks

    alarms = pl.DataFrame(
        [
            _alarm_row("s1", 1, 2.0, 3),  # onset 5 s: lead 3 s (the earliest warning)
            _alarm_row("s2", 1, 7.5, 1),  # onset 8 s: lead 0.5 s
            _alarm_row("s3", 2, None, 0),  # onset 4 s, no alarm: missed (the latest)
            _alarm_row("s4", 0, 1.0, 5),  # failure-free, 5 alarm windows
            _alarm_row("s5", 0, 1.0, 9),  # failure-free, 9: the most
            _alarm_row("s5", 0, 1.0, 20, confidence=0.9),  # another level: not the headline's
            _alarm_row("s4", 0, 1.0, 50, scorer="ref", kind="reference"),  # a reference: left out
        ]
    )
    onsets = {"s1": [5.0], "s2": [8.0], "s3": [4.0, 6.0]}
    failures = pl.DataFrame(
        [
            {"protocol": "corrected", "simulation": sim, "onset_t_ns": int((t + 10) * 1e9)}
            for sim, times in onsets.items()
            for t in times
        ]
    )
    # every run starts at t = 10 s: leads are taken from each run's first frame
    frames = pl.DataFrame({"simulation": ["s1", "s2", "s3", "s4", "s5"], "t_ns": [int(10e9)] * 5})
    levels = pl.DataFrame(
        {"protocol": ["corrected"] * 2, "method": ["m", "ref"], "confidence": [0.99, 0.99]}
    )
    picks = gallery_picks(alarms, failures, frames, levels, "corrected")
    assert [(p["method"], p["pick"], p["simulation"]) for p in picks] == [
        ("m", "largest_lead", "s1"),
        ("m", "smallest_lead", "s3"),
        ("m", "most_alarms", "s5"),
    ]
    assert picks[0]["lead_s"] == pytest.approx(3.0) and picks[1]["lead_s"] is None


def test_write_report_from_a_results_folder(tmp_path, results):
    write_results(tmp_path, results, {"command": "evaluate", "config": {}})
    out = write_report(tmp_path, ReportOptions(max_timelines=0))
    assert out.html.is_file() and out.markdown.is_file()
    assert not any(p.name.startswith("timeline") for p in out.figures)


def test_table_cells_keep_confidence_levels_apart():
    from workbench.report.document import format_cell as _fmt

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
