"""A Markdown table of `workbench study failsafe --json` outputs, one row per study.

    .venv/bin/python scripts/failsafe_table.py out/fs-*.json

Columns: mode (and fallback), calibration method and confidence, failures without and with,
prevented (fraction), caused, nominal interventions and per km, autonomy ratios, stranded runs,
lead time p10/p50/p90 (unwarned), time to safe p50/max, false-alarm rate on held-out nominal
windows against alpha.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HEADER = (
    "| mode | calibration | failures without | with | prevented | caused | nominal km "
    "| nominal interventions (/km) | autonomy anomalous | autonomy nominal | stranded "
    "| lead time s p10/p50/p90 (unwarned) | time to safe s p50/max | false-alarm rate "
    "(windows) vs alpha |"
)


def _f(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def row(summary: dict) -> str:
    """One study's line."""
    s = summary
    mode = s["mode"] + (f" {s['fallback']}" if s.get("fallback") else "")
    lead, safe = s["lead_time_s"], s["time_to_safe_s"]
    fraction = s["prevented_fraction"]
    cells = [
        mode,
        f"{s['calibration_method']} {s['confidence']}",
        str(s["failures_without"]),
        str(s["failures_with"]),
        f"{s['prevented']} ({_f(None if fraction is None else 100 * fraction, 0)} %)",
        str(s["caused"]),
        _f(s["nominal_km"]),
        f"{s['nominal_interventions']} ({_f(s['nominal_interventions_per_km'])})",
        _f(s["autonomy_ratio_anomalous"]),
        _f(s["autonomy_ratio_nominal"]),
        str(s["stranded"]),
        f"{_f(lead['p10'], 1)}/{_f(lead['p50'], 1)}/{_f(lead['p90'], 1)} ({lead['unwarned']})",
        f"{_f(safe['p50'], 1)}/{_f(safe['max'], 1)}",
        f"{_f(s['nominal_false_alarm_rate'], 4)} ({s['held_out_nominal_windows']}) vs "
        f"{s['alpha']:.3g}",
    ]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="+", type=Path, help="JSON outputs of --json")
    args = parser.parse_args(argv)
    print(HEADER)
    print("|" + "---|" * HEADER.count(" | ") + "---|")
    for path in args.studies:
        print(row(json.loads(path.read_text())["summary"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
