"""The online-monitor options that `simulate` and `study failsafe` share (their declarations;
the values go into ``workbench.pipeline.monitor.MonitorOptions``)."""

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
    3.0, "--safe-speed", help="With --failsafe slow: speed while an alarm is on, m/s."
)
QUIET_PERIOD_OPTION = typer.Option(
    2.0, "--quiet-period", help="With --failsafe: seconds without alarm before cruising again."
)
