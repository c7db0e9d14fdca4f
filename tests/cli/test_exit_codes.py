"""The exit-code rule (README, "Exit codes"): 2 when the request is wrong (an option, its value,
a number out of range, an unknown scorer), 1 when the data is; never a traceback."""

from __future__ import annotations

import re
import socket

import pytest
from typer.testing import CliRunner

from cli import _common
from cli.main import app
from tests.factories import make_simulation, write_log

runner = CliRunner()


@pytest.fixture(scope="module")
def scored_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    rng = __import__("numpy").random.default_rng(0)
    return write_log(
        folder / "nom.mcap",
        make_simulation(name="nom", role="nominal", n_frames=40, scores={"a": rng.random(40)}),
    )


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["evaluate", "{log}", "--out", "{tmp}/r", "--confidence", "1.5"], "between 0 and 1"),
        (["evaluate", "{log}", "--out", "{tmp}/r", "--confidence", "abc"], "--confidence"),
        (["evaluate", "{log}", "--out", "{tmp}/r", "--ttf", "0"], "times to failure"),
        (["simulate", "--laps", "0", "--out", "{tmp}/s.mcap", "-q"], "laps must be > 0"),
        (["score", "{log}", "-s", "magic", "--out", "{tmp}/o"], "unknown scorer 'magic'"),
        (["view", "{log}", "--confidence", "2", "--save", "{tmp}/v.rrd"], "confidence"),
        (["info", "--no-such-option"], "No such option"),
    ],
)
def test_usage_errors_exit_2(scored_log, tmp_path, args, says):
    argv = [a.format(log=scored_log, tmp=tmp_path) for a in args]
    result = runner.invoke(app, argv)
    assert result.exit_code == 2, result.output
    assert says in result.output and "Traceback" not in result.output
    assert _common.run(app, argv) == 2  # the console entry point agrees


def test_data_errors_exit_1(tmp_path):
    foreign = tmp_path / "x.mcap"
    foreign.write_text("hello")
    result = runner.invoke(app, ["info", str(foreign)])
    assert result.exit_code == 1 and "not an MCAP file" in result.output


def test_a_busy_viewer_port_names_the_port_and_how_to_pick_another(scored_log):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for option in ("--port", "--web-port"):
            result = runner.invoke(app, ["view", str(scored_log), "--serve", option, str(port)])
            assert result.exit_code == 2, result.output
            assert f"port {port} on 127.0.0.1 is already in use ({option} {port}" in result.output
            assert f"choose another with {option} N" in result.output
            assert "display" not in result.output


@pytest.mark.parametrize("value", ["nan", "inf"])
@pytest.mark.parametrize(
    "args",
    [
        ["evaluate", "{log}", "--out", "{tmp}/r", "--protocol", "icst2024"],
        ["simulate", "--duration", "0.5", "--out", "{tmp}/s.mcap", "-q"],
    ],
)
def test_fps_nan_and_inf_are_usage_errors_everywhere(scored_log, tmp_path, args, value):
    argv = [a.format(log=scored_log, tmp=tmp_path) for a in args] + ["--fps", value]
    result = runner.invoke(app, argv)
    assert result.exit_code == 2, result.output
    # simulate's floor is 1 fps (N11 of issue #33), evaluate takes any positive rate
    assert re.search(r"fps must be a finite number (> 0|>= 1), got (nan|inf)", result.output)
