"""N14 (issue #33): a file or folder name that is not valid UTF-8 is refused, naming the path
with its odd bytes escaped, instead of crashing where the path is recorded or printed."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.factories import make_simulation, write_log, write_udacity_log

runner = CliRunner()


@pytest.mark.parametrize("command", ["score", "evaluate", "ingest"])
def test_a_name_that_is_not_utf8_is_a_usage_error_naming_it(tmp_path, command):
    odd = tmp_path / os.fsdecode(b"run\xff")
    if command == "ingest":
        args = ["ingest", "udacity", str(write_udacity_log(odd)), "--out", str(tmp_path / "o")]
    else:
        log = write_log(tmp_path / "ok.mcap", make_simulation(n_frames=4, scores={"a": [0.1] * 4}))
        odd.mkdir()
        copy = odd / "log.mcap"
        copy.write_bytes(log.read_bytes())
        extra = ["--out", str(tmp_path / "r")] + (
            ["-s", "mc_dropout"] if command == "score" else []
        )
        args = [command, str(copy), *extra]
    result = runner.invoke(app, [*args, "-q"])
    assert result.exit_code == 2, result.output
    assert "run\\xff" in result.output and "not valid UTF-8" in result.output
    assert "Traceback" not in result.output
