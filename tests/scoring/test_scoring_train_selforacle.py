"""`workbench train selforacle` end to end, then the trained VAE scores a log."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from tests.factories import make_simulation, write_log
from workbench.cli.main import app
from workbench.io import read_frame_table
from workbench.models.checkpoints import load_checkpoint
from workbench.models.selforacle import SelfOracleVAE


@pytest.mark.slow
def test_train_selforacle_then_score_with_it(tmp_path):
    nominal = write_log(
        tmp_path / "nominal.mcap",
        make_simulation(n_frames=8, image_shape=(40, 80), role="nominal", name="nom"),
    )
    out = tmp_path / "so.safetensors"
    runner = CliRunner()
    result = runner.invoke(
        app, ["train", "selforacle", str(nominal), "--out", str(out), "--epochs", "2", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    model, card = load_checkpoint(out, expect="selforacle")
    assert (
        isinstance(model, SelfOracleVAE)
        and card["training_data"][0]["frames"] == 8
        and len(card["losses"]) == 2
    )
    scored = runner.invoke(
        app,
        [
            "score",
            str(nominal),
            "--scorer",
            f"selforacle:model={out}",
            "--out",
            str(tmp_path / "d"),
            "-q",
        ],
    )
    assert scored.exit_code == 0, scored.output
    table = read_frame_table(tmp_path / "d" / "nominal.mcap")
    assert (
        table.df["score:selforacle"].null_count() == 0 and (table.df["score:selforacle"] > 0).all()
    )


def test_train_selforacle_refuses_anomalous_logs(tmp_path):
    anomalous = write_log(tmp_path / "fog.mcap", make_simulation(n_frames=3, role="anomalous"))
    result = CliRunner().invoke(
        app, ["train", "selforacle", str(anomalous), "--out", str(tmp_path / "x")]
    )
    assert result.exit_code == 1 and "nominal logs only" in result.output


@pytest.mark.slow
def test_the_trained_vae_has_one_home_that_the_default_scorer_finds(tmp_path, monkeypatch):
    nominal = write_log(
        tmp_path / "nominal.mcap",
        make_simulation(n_frames=4, image_shape=(40, 80), role="nominal", name="nom"),
    )
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    score = ["score", str(nominal), "--scorer", "selforacle", "--out", "derived", "-q"]
    missing = runner.invoke(app, score)
    assert missing.exit_code == 1
    for hint in (
        str(tmp_path / "models" / "selforacle.safetensors"),  # where it looked
        "`workbench train selforacle NOMINAL.mcap` writes it",
        "selforacle:model=PATH",
        "DEMO_OUT/models/selforacle.safetensors",  # where the demo puts its own
    ):
        assert hint in " ".join(missing.output.split()), missing.output
    trained = runner.invoke(app, ["train", "selforacle", str(nominal), "--epochs", "1", "-q"])
    assert trained.exit_code == 0, trained.output
    assert "wrote models/selforacle.safetensors" in trained.output
    scored = runner.invoke(app, score)
    assert scored.exit_code == 0, scored.output
    assert (
        read_frame_table(tmp_path / "derived" / "nominal.mcap").scorers["selforacle"]["config"][
            "model"
        ]
        == "models/selforacle.safetensors"
    )
