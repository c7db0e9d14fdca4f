"""Round-3 probes of `study failsafe` (issue #33: N21, N32's --confidence and --out)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()


def _study(tmp_path, *extra: str):
    campaign = tmp_path / "c.toml"
    campaign.write_text('duration_s = 0.3\ntrack = "oval"\n[[runs]]\nname = "r"\n')
    args = [
        "study", "failsafe", "--campaign", str(campaign), "--calibration", str(tmp_path / "cal"),
        "--monitor", "mc_dropout", "--quiet", *extra,
    ]  # fmt: skip
    return runner.invoke(app, args)


def test_json_errors_are_one_json_object_on_stdout(tmp_path):
    """N21: a pipeline reading --json output gets the error as JSON, not an empty stdout."""
    result = _study(tmp_path, "--out", str(tmp_path / "s"), "--json")
    assert result.exit_code == 1, result.output
    payload = json.loads(result.stdout)
    assert set(payload) == {"error"}
    assert (
        payload["error"]["exit_code"] == 1 and str(tmp_path / "cal") in payload["error"]["message"]
    )
    assert payload["error"]["type"] == "LogFormatError"


@pytest.mark.parametrize("option", ["--confidence", "--release-confidence"])
def test_a_confidence_outside_zero_one_is_a_usage_error(tmp_path, option):
    """N32: --confidence 1.5 exited 1 (a data error) after looking for its threshold."""
    result = _study(tmp_path, "--out", str(tmp_path / "s"), option, "1.5")
    assert result.exit_code == 2, result.output
    assert f"{option} must be between 0 and 1 (exclusive), got 1.5" in result.output


def test_an_out_that_cannot_be_a_folder_is_found_before_the_first_run(tmp_path):
    """N32: an --out that cannot be written was found only when the first run was saved."""
    (tmp_path / "file").write_text("")
    (tmp_path / "cal").mkdir()
    result = _study(tmp_path, "--out", str(tmp_path / "file" / "s"))
    assert result.exit_code == 2, result.output
    assert f"{tmp_path / 'file'} is a file, not a folder" in result.output
