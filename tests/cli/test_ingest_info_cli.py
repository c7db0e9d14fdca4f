"""The CLI of ingest and info through typer's CliRunner: exit codes, messages, --json."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from tests.factories import write_udacity_log
from workbench.cli import _common
from workbench.cli.main import app

runner = CliRunner()


def test_ingest_then_info_json(tmp_path):
    folder = write_udacity_log(tmp_path / "DAVE2-Track1-Rain", "icse20", 10, crashed=[4, 5])
    out = tmp_path / "rain.mcap"
    result = runner.invoke(
        app,
        ["ingest", "udacity", str(folder), "--out", str(out), "--benchmark", "icse20", "--quiet"],
    )
    assert result.exit_code == 0, result.output
    assert "10 frames (icse20 CSV" in result.output and "1 failures" in result.output
    result = runner.invoke(app, ["info", str(out), "--json"])
    assert result.exit_code == 0, result.output
    [summary] = json.loads(result.output)
    assert (
        summary["frames"] == 10
        and summary["failures"] == 1
        and summary["failure_onset_frames"] == [4]
    )
    assert summary["simulation"]["benchmark"] == "icse20" and summary["measured_fps"] == 20.0
    topics = {c["topic"]: c["messages"] for c in summary["channels"]}
    assert topics["/camera/front"] == 10 and topics["/track/off_track"] == 10
    human = runner.invoke(app, ["info", str(out)])
    assert human.exit_code == 0 and "DAVE2-Track1-Rain" in human.output


def test_bad_input_exits_1_with_message_and_no_traceback(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "driving_log.csv").write_text("")
    result = runner.invoke(
        app, ["ingest", "udacity", str(tmp_path / "empty"), "--out", str(tmp_path / "o.mcap")]
    )
    assert result.exit_code == 1
    assert "empty CSV" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "o.mcap").exists()


def test_missing_fps_is_a_usage_error(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "original", 3, names="plain")
    result = runner.invoke(
        app, ["ingest", "udacity", str(folder), "--out", str(tmp_path / "o.mcap")]
    )
    assert result.exit_code == 2 and "--fps" in result.output


def test_console_entry_point_exit_codes(tmp_path, capsys):
    foreign = tmp_path / "x.mcap"
    foreign.write_text("hello")
    assert _common.run(app, ["info", str(foreign)]) == 1
    assert "not an MCAP file" in capsys.readouterr().err
    assert _common.run(app, ["info", "--no-such-option"]) == 2
