"""Round-3 probes of `view` (issue #33: N24's port)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from cli.main import app


@pytest.mark.parametrize("option", ["--port", "--web-port"])
def test_a_port_outside_the_tcp_range_is_a_usage_error(tmp_path, option):
    """N24: --port 70000 ended in an OverflowError (exit 1)."""
    log = tmp_path / "x.mcap"
    log.write_bytes(b"")
    result = CliRunner().invoke(app, ["view", str(log), "--serve", option, "70000"])
    assert result.exit_code == 2, result.output
    assert "65535" in result.output and "Traceback" not in result.output
