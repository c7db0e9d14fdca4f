"""The library speaks in settings, the CLI in flags: a :class:`SettingError` names the setting as
the library calls it, the command line names the flag that sets it, with the same exit code."""

from __future__ import annotations

import pickle

import pytest
from typer.testing import CliRunner

from workbench.cli import _common
from workbench.cli.main import app
from workbench.distributed import make_executor
from workbench.errors import ConfigError, SettingError

runner = CliRunner()


def test_a_setting_error_says_the_setting_and_renders_it_as_asked():
    error = SettingError(("jobs", "executor"), "{jobs} is only for {executor} processes")
    assert str(error) == "jobs is only for executor processes"
    assert error.setting == "jobs" and error.exit_code == 2 and isinstance(error, ConfigError)
    assert error.render(lambda s: f"<{s}>") == "<jobs> is only for <executor> processes"
    again = pickle.loads(pickle.dumps(error))  # as it comes back from a worker process
    assert (type(again), str(again), again.settings) == (SettingError, str(error), error.settings)


def test_the_cli_names_a_setting_by_its_flag_default_mapped_or_the_commands_own():
    error = SettingError(("out_dir", "safe_speed", "scorer"), "{out_dir} {safe_speed} {scorer}")
    assert _common.message(error) == "--out --safe-speed --scorer"
    assert _common.message(error, _common.MONITOR_FLAGS) == "--out --safe-speed --monitor"
    assert _common.message(ConfigError("{jobs}")) == "{jobs}"  # only a SettingError is rendered
    assert _common.message(SettingError("session_gap_s", "{session_gap_s} 0")) == "--session-gap 0"


def test_the_library_error_has_no_flag_and_the_command_line_has_it(tmp_path):
    with pytest.raises(SettingError, match="^jobs is only for executor processes$"):
        make_executor("local", jobs=2)
    result = runner.invoke(
        app, ["score", str(tmp_path / "a.mcap"), "-s", "mc_dropout", "--out", str(tmp_path / "o"),
              "--jobs", "2"],
    )  # fmt: skip
    assert result.exit_code == 2
    assert "error: --jobs is only for --executor processes" in " ".join(result.output.split())


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["simulate", "--calibration", "{tmp}", "--duration", "1", "-q"],
         "--calibration and --failsafe go with --monitor SCORER"),
        (["view", "{a}", "{b}", "--save", "{tmp}/v.rrd"], "--save takes a folder"),
    ],
)  # fmt: skip
def test_a_command_renders_the_settings_it_names_otherwise(tmp_path, args, says):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    a.touch(), b.touch()
    filled = [x.format(tmp=tmp_path, a=a, b=b) for x in args]
    result = runner.invoke(app, filled)
    assert result.exit_code == 2, result.output
    assert says in " ".join(result.output.split())
