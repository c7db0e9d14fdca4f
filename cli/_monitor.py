"""The online-monitor options that `simulate` and `study failsafe` share: their declarations, the
one helper that builds ``workbench.monitoring.build.MonitorOptions`` from their values (by
keyword), and the decorator that gives `simulate` its monitor flags as one parameter."""

from __future__ import annotations

import functools
import inspect
from pathlib import Path
from typing import Any

import typer

from workbench import defaults

MONITOR_OPTION = typer.Option(
    None,
    "--monitor",
    help="Score every frame online with this scorer (NAME[:k=v,...], as in `workbench score`) "
    "and raise alarms.",
)
CALIBRATION_OPTION = typer.Option(
    None,
    "--calibration",
    help="With --monitor: a `workbench evaluate` results folder holding the scorer's thresholds.",
)

CONFIDENCE_OPTION = typer.Option(
    defaults.OPERATING_CONFIDENCE,
    "--confidence",
    help="With --monitor: confidence level of the threshold.",
)
CALIBRATION_BENCHMARK_OPTION = typer.Option(
    None,
    "--calibration-benchmark",
    help="With --monitor: which benchmark's threshold (needed when the folder has several).",
)
SAFE_SPEED_OPTION = typer.Option(
    defaults.SAFE_SPEED,
    "--safe-speed",
    help="With --failsafe slow or handover: speed while engaged, m/s.",
)
QUIET_PERIOD_OPTION = typer.Option(
    defaults.QUIET_S,
    "--quiet-period",
    help="With --failsafe: seconds the window maximum must stay below the release threshold.",
)
FAILSAFE_HELP = (
    "With --monitor: act on alarms: 'slow' (to --safe-speed, the network steers), 'stop' "
    "(brake to a halt, the network keeps the lane) or 'handover' (--fallback steers at "
    "--safe-speed); release under the rule of --release-confidence, --quiet-period, --min-hold."
)
RELEASE_CONFIDENCE_OPTION = typer.Option(
    defaults.RELEASE_CONFIDENCE,
    "--release-confidence",
    help="With --failsafe: confidence level of the lower release threshold (hysteresis); the "
    "window maximum must stay below it for --quiet-period seconds.",
)
MIN_HOLD_OPTION = typer.Option(
    defaults.MIN_HOLD_S, "--min-hold", help="With --failsafe: shortest intervention, seconds."
)
MAX_STOP_OPTION = typer.Option(
    defaults.MAX_STOP_S,
    "--max-stop",
    help="With --failsafe stop: seconds engaged after which the run ends 'stranded'.",
)
FALLBACK_OPTION = typer.Option(
    defaults.FALLBACK,
    "--fallback",
    help="With --failsafe handover: 'lanekeeper' (OpenCV lane markings in the camera frame, "
    "what the car itself can see) or 'expert' (privileged: the true lane geometry, the "
    "stand-in for a safety driver).",
)
CALIBRATION_METHOD_OPTION = typer.Option(
    defaults.CALIBRATION_METHOD,
    "--calibration-method",
    help="With --monitor: 'gamma' (the paper's Gamma fit) or 'conformal' (split-conformal "
    "quantile of the nominal window maxima: false-alarm rate <= 1 - confidence).",
)
FAILSAFE_OPTION = typer.Option(None, "--failsafe", help=FAILSAFE_HELP)

# The monitor flags of `simulate`, in the order of its --help: (parameter, type, declaration).
SIMULATE_FLAGS: tuple[tuple[str, Any, Any], ...] = (
    ("monitor", str | None, MONITOR_OPTION),
    ("calibration", Path | None, CALIBRATION_OPTION),
    ("confidence", float, CONFIDENCE_OPTION),
    ("calibration_benchmark", str | None, CALIBRATION_BENCHMARK_OPTION),
    ("failsafe", str | None, FAILSAFE_OPTION),
    ("safe_speed", float, SAFE_SPEED_OPTION),
    ("quiet_period", float, QUIET_PERIOD_OPTION),
    ("release_confidence", float, RELEASE_CONFIDENCE_OPTION),
    ("min_hold", float, MIN_HOLD_OPTION),
    ("max_stop", float, MAX_STOP_OPTION),
    ("fallback", str, FALLBACK_OPTION),
    ("calibration_method", str, CALIBRATION_METHOD_OPTION),
)

# A command's parameter -> the MonitorOptions field it sets (the flags say "--quiet-period",
# the library "quiet_s").
_FIELDS = {
    "monitor": "scorer",
    "calibration": "calibration",
    "confidence": "confidence",
    "calibration_benchmark": "benchmark",
    "failsafe": "failsafe",
    "safe_speed": "safe_speed",
    "quiet_period": "quiet_s",
    "release_confidence": "release_confidence",
    "min_hold": "min_hold_s",
    "max_stop": "max_stop_s",
    "fallback": "fallback",
    "calibration_method": "method",
    "trigger": "trigger",
    "condition_level": "condition_level",
    "handover_share": "handover_share",
}


def monitor_options(**flags: Any) -> Any:
    """``MonitorOptions`` from the values of a command's monitor flags, named as its
    parameters are (:data:`SIMULATE_FLAGS`, and `study failsafe`'s trigger flags)."""
    from workbench.monitoring.build import MonitorOptions

    return MonitorOptions(**{_FIELDS[name]: value for name, value in flags.items()})


def with_monitor_flags(command: Any) -> Any:
    """Give a command the flags of :data:`SIMULATE_FLAGS` in place of its parameter
    ``monitor_flags``, which receives their values as one dict (typer reads the signature, so
    --help and parsing are as if each flag were a parameter of its own)."""
    signature = inspect.signature(command, eval_str=True)
    params = list(signature.parameters.values())
    at = [p.name for p in params].index("monitor_flags")
    flags = [
        inspect.Parameter(
            name, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=option, annotation=kind
        )
        for name, kind, option in SIMULATE_FLAGS
    ]

    @functools.wraps(command)
    def wrapper(**kwargs: Any) -> Any:
        values = {name: kwargs.pop(name) for name, _kind, _option in SIMULATE_FLAGS}
        return command(**kwargs, monitor_flags=values)

    wrapper.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=[*params[:at], *flags, *params[at + 1 :]]
    )
    return wrapper
