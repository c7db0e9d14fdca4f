"""Round-3 probes of `simulate` and campaigns (issue #33: N10, N11, N28-N30)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.main import app
from tests.factories import make_simulation, write_log

runner = CliRunner()


def _simulate(*args: str):
    return runner.invoke(app, ["simulate", "--track", "oval", "--duration", "0.2", "-q", *args])


def test_simulate_refuses_to_replace_an_existing_file_without_force(tmp_path: Path) -> None:
    """N10: an existing log (here a scored one), or a foreign file, is never silently replaced."""
    log = tmp_path / "scored.mcap"
    write_log(log, make_simulation(name="precious", n_frames=4, scores={"s": [0.1] * 4}))
    before = log.read_bytes()
    result = _simulate("--out", str(log))
    assert result.exit_code == 2, result.output
    assert "a workbench log of simulation 'precious'" in result.output
    assert "--force" in result.output and log.read_bytes() == before
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"not a log")
    result = _simulate("--out", str(foreign))
    assert result.exit_code == 2 and "is not a workbench log" in result.output
    assert foreign.read_bytes() == b"not a log"
    forced = _simulate("--out", str(log), "--force")
    assert forced.exit_code == 0, forced.output
    assert log.read_bytes() != before
