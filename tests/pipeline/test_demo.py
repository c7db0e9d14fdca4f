"""The demo pipeline end to end on a cut-down input: two short logs, the shipped models."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.factories import make_simulation, write_log
from workbench.cli.main import app
from workbench.resources import shipped_models_dir

MODELS = shipped_models_dir()


@pytest.mark.slow
@pytest.mark.skipif(not (MODELS / "dave2-de5").is_dir(), reason="sample_logs/models not generated")
def test_demo_scores_evaluates_reports_and_records(tmp_path, monkeypatch):
    logs = [
        write_log(
            tmp_path / "nominal.mcap",
            make_simulation(
                n_frames=80,
                fps=20,
                name="nominal",
                benchmark="sample",
                role="nominal",
                image_shape=(160, 320),
                distinct_frames=80,
                seed=1,
            ),
        ),
        write_log(
            tmp_path / "fog.mcap",
            make_simulation(
                n_frames=100,
                fps=20,
                onsets=[70],
                name="fog",
                benchmark="sample",
                role="anomalous",
                image_shape=(160, 320),
                distinct_frames=100,
                seed=2,
            ),
        ),
    ]
    # as `workbench demo --out demo` from a folder of the user's: a relative --out
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    shipped = sorted(MODELS.parent.rglob("*"))
    out = Path("demo")
    # the demo's scorers, made cheap: fewer MC-Dropout and SmoothGrad samples
    cheap = [
        "deep_ensemble",
        "mc_dropout:samples=4",
        "selforacle:model={selforacle}",
        "thirdeye:smooth_samples=2",
    ]
    args = ["demo", *map(str, logs), "--out", str(out), "--selforacle-epochs", "1", "--quiet"]
    args += [item for spec in cheap for item in ("--scorer", spec)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    for label in ("de5", "mcd_s4", "selforacle", "thirdeye_avg", "thirdeye_avg_grad"):
        assert label in result.output
    assert (out / "results" / "report.html").stat().st_size > 10_000
    assert (out / "fog.rrd").stat().st_size > 0
    assert sorted(p.name for p in (out / "scored").glob("*.mcap")) == ["fog.mcap", "nominal.mcap"]
    # it wrote only under --out: not beside its inputs, not into the shipped data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fog.mcap", "nominal.mcap", "work"]
    assert [p.name for p in Path().iterdir()] == ["demo"]
    assert sorted(MODELS.parent.rglob("*")) == shipped
    # a second run resumes: nothing is trained or scored again (the trained model and the
    # scored logs are not rewritten; their modification times tell, not a wall-clock figure)
    made = sorted((out / "models").rglob("*")) + sorted((out / "scored").glob("*.mcap"))
    stamps = {p: p.stat().st_mtime_ns for p in made if p.is_file()}
    assert len(stamps) >= 3
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
