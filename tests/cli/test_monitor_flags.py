"""The monitor flags of `simulate`: declared once (cli/_monitor.py), parsed as flags of their
own, handed to MonitorOptions by keyword, with the library's defaults."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from typer.testing import CliRunner

from workbench import defaults
from workbench.cli import _monitor
from workbench.cli.main import app
from workbench.errors import ConfigError
from workbench.monitoring.build import MonitorOptions
from workbench.monitoring.failsafe import FailSafeConfig

runner = CliRunner()

GIVEN = {
    "--monitor": ("monitor", "mc_dropout", "mc_dropout"),
    "--calibration": ("calibration", "results", Path("results")),
    "--confidence": ("confidence", "0.99", 0.99),
    "--calibration-benchmark": ("calibration_benchmark", "b", "b"),
    "--failsafe": ("failsafe", "handover", "handover"),
    "--safe-speed": ("safe_speed", "2.5", 2.5),
    "--quiet-period": ("quiet_period", "1.5", 1.5),
    "--release-confidence": ("release_confidence", "0.9", 0.9),
    "--min-hold": ("min_hold", "4", 4.0),
    "--max-stop": ("max_stop", "20", 20.0),
    "--fallback": ("fallback", "expert", "expert"),
    "--calibration-method": ("calibration_method", "conformal", "conformal"),
}


def _captured(monkeypatch: pytest.MonkeyPatch, args: list[str]) -> dict[str, object]:
    """What `simulate ARGS` hands to monitor_options (stopped there with an error)."""
    seen: dict[str, object] = {}

    def capture(**flags: object) -> None:
        seen.update(flags)
        raise ConfigError("stop here")

    monkeypatch.setattr(_monitor, "monitor_options", capture)
    monkeypatch.setattr("workbench.cli.simulate.monitor_options", capture)
    result = runner.invoke(app, ["simulate", *args])
    assert result.exit_code != 0 and "stop here" in result.output, result.output
    return seen


def test_every_monitor_flag_reaches_its_parameter(monkeypatch: pytest.MonkeyPatch) -> None:
    args = [text for flag, (_, value, _) in GIVEN.items() for text in (flag, value)]
    seen = _captured(monkeypatch, args)
    assert seen == {name: parsed for name, _, parsed in GIVEN.values()}
    assert [name for name, _, _ in _monitor.SIMULATE_FLAGS] == [n for n, _, _ in GIVEN.values()]


def test_without_a_failsafe_there_is_no_release_threshold(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = _captured(monkeypatch, ["--monitor", "mc_dropout", "--calibration", "results"])
    assert seen["release_confidence"] is None and seen["failsafe"] is None


def test_the_flags_show_the_library_defaults() -> None:
    options, failsafe = MonitorOptions(), FailSafeConfig("slow")
    shown = {name: option.default for name, _, option in _monitor.SIMULATE_FLAGS}
    assert shown["confidence"] == options.confidence == defaults.OPERATING_CONFIDENCE
    assert shown["calibration_method"] == options.method
    for name, field in (
        ("safe_speed", "safe_speed"),
        ("quiet_period", "quiet_s"),
        ("min_hold", "min_hold_s"),
        ("max_stop", "max_stop_s"),
        ("fallback", "fallback"),
    ):
        assert shown[name] == getattr(options, field) == getattr(failsafe, field), name
    # the CLI's release threshold is on by default; the library's default releases at the
    # engage threshold
    assert shown["release_confidence"] == defaults.RELEASE_CONFIDENCE
    assert options.release_confidence is None


def test_monitor_options_sets_each_field_by_name(tmp_path: Path) -> None:
    values = {name: parsed for name, _, parsed in GIVEN.values()}
    values.update(trigger="monitor", condition_level=None, handover_share=None)
    built = _monitor.monitor_options(**values)
    fields = {f.name: getattr(built, f.name) for f in dataclasses.fields(built)}
    assert fields == {
        "scorer": "mc_dropout",
        "calibration": Path("results"),
        "confidence": 0.99,
        "benchmark": "b",
        "failsafe": "handover",
        "safe_speed": 2.5,
        "quiet_s": 1.5,
        "release_confidence": 0.9,
        "min_hold_s": 4.0,
        "max_stop_s": 20.0,
        "fallback": "expert",
        "method": "conformal",
        "trigger": "monitor",
        "condition_level": None,
        "handover_share": None,
    }
