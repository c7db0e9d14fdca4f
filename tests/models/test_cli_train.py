"""`workbench train dave2` through the real CLI."""

from __future__ import annotations

from typer.testing import CliRunner

from tests.models.road_logs import write_road_log
from workbench.cli.main import app
from workbench.models.checkpoints import load_checkpoint

runner = CliRunner()


def test_train_dave2_writes_a_mutant_checkpoint(tmp_path):
    log = write_road_log(tmp_path / "road.mcap", n_frames=20)
    out = tmp_path / "mutant.safetensors"
    result = runner.invoke(
        app,
        ["train", "dave2", str(log), "--out", str(out), "--epochs", "1", "--batch-size", "8",
         "--mutant", "change_loss:mae", "--dropout", "0.1", "--seed", "4", "--quiet"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and "1 model" in result.output
    model, card = load_checkpoint(out, expect="dave2")
    assert card["mutant"] == "change_loss:mae" and card["training"]["loss"] == "mae"
    assert card["config"]["dropout_rate"] == 0.1 and card["seed"] == 4


def test_train_dave2_reports_a_bad_mutant_without_traceback(tmp_path):
    log = write_road_log(tmp_path / "road.mcap", n_frames=4)
    result = runner.invoke(
        app, ["train", "dave2", str(log), "--out", str(tmp_path / "m"), "--mutant", "oops:1"]
    )
    assert result.exit_code == 2  # a usage error: a bad --mutant value
    assert "unknown mutation operator" in result.output and "Traceback" not in result.output
