"""The online-monitor options that `simulate` and `study failsafe` share (their declarations;
the values go into ``workbench.monitoring.build.MonitorOptions``)."""

from __future__ import annotations

import typer

CONFIDENCE_OPTION = typer.Option(
    0.999, "--confidence", help="With --monitor: confidence level of the threshold."
)
CALIBRATION_BENCHMARK_OPTION = typer.Option(
    None,
    "--calibration-benchmark",
    help="With --monitor: which benchmark's threshold (needed when the folder has several).",
)
SAFE_SPEED_OPTION = typer.Option(
    3.0, "--safe-speed", help="With --failsafe slow or handover: speed while engaged, m/s."
)
QUIET_PERIOD_OPTION = typer.Option(
    2.0,
    "--quiet-period",
    help="With --failsafe: seconds the window maximum must stay below the release threshold.",
)
FAILSAFE_HELP = (
    "With --monitor: act on alarms: 'slow' (to --safe-speed, the network steers), 'stop' "
    "(brake to a halt, the network keeps the lane) or 'handover' (--fallback steers at "
    "--safe-speed); release under the rule of --release-confidence, --quiet-period, --min-hold."
)
RELEASE_CONFIDENCE_OPTION = typer.Option(
    0.95,
    "--release-confidence",
    help="With --failsafe: confidence level of the lower release threshold (hysteresis); the "
    "window maximum must stay below it for --quiet-period seconds.",
)
MIN_HOLD_OPTION = typer.Option(
    3.0, "--min-hold", help="With --failsafe: shortest intervention, seconds."
)
MAX_STOP_OPTION = typer.Option(
    30.0,
    "--max-stop",
    help="With --failsafe stop: seconds engaged after which the run ends 'stranded'.",
)
FALLBACK_OPTION = typer.Option(
    "lanekeeper",
    "--fallback",
    help="With --failsafe handover: 'lanekeeper' (OpenCV lane markings in the camera frame, "
    "what the car itself can see) or 'expert' (privileged: the true lane geometry, the "
    "stand-in for a safety driver).",
)
CALIBRATION_METHOD_OPTION = typer.Option(
    "gamma",
    "--calibration-method",
    help="With --monitor: 'gamma' (the paper's Gamma fit) or 'conformal' (split-conformal "
    "quantile of the nominal window maxima: false-alarm rate <= 1 - confidence).",
)
