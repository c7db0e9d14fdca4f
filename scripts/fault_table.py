"""Failures of the expert, the lane keeper and the DE5 driver in one lap of `lake` under each
camera, lens, road, mounting and timing fault at intensities 0.5 and 1.0 (and nominal).

    .venv/bin/python scripts/fault_table.py --out out/fault_table [--drivers expert,lanekeeper,de5]
        [--intensities 0.5,1] [--table] [--reverse]

One lap per cell, seed 0. The expert (pure pursuit on the true centreline, the campaigns'
recording driver) and the DE5 ensemble (sample_logs/models/dave2-de5, the system under test of
the benchmark) drive at the benchmark's 8 m/s; the lane keeper (the fail-safe's OpenCV fallback)
at the fail-safe's 3 m/s safe speed, where it takes over. The expert does not look at the
image: it drives without rendering, so only the timing faults reach it (a control).

Each cell is written as soon as it is driven (``OUT/<driver>__<condition>.json``) and skipped
when present, so an interrupted run resumes, and a second process started with ``--reverse``
on the same folder shares the work (the two meet in the middle). ``--table`` prints the
Markdown table of the cells found (failures in the lap, and in brackets the mean |CTE| in m;
``-`` for a cell not driven yet) without driving any.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.io.atomic import atomic_output  # noqa: E402
from workbench.sim import EpisodeSpec, ExpertDriver, build_simulator, run_episode  # noqa: E402
from workbench.sim.weather import EFFECTS  # noqa: E402

WEATHER = ("fog", "rain", "snow", "night")
SPEEDS = {"expert": 8.0, "lanekeeper": 3.0, "de5": 8.0}
DE5 = Path(__file__).resolve().parents[1] / "sample_logs" / "models" / "dave2-de5"


def faults() -> list[str]:
    """The registered faults (every effect but the weather), in registration order."""
    return [name for name in EFFECTS if name not in WEATHER]


def _driver(name: str, sim):  # noqa: ANN001, ANN202
    if name == "expert":
        return ExpertDriver(sim.track, vehicle=sim.vehicle, fps=sim.fps)
    if name == "lanekeeper":
        from workbench.monitoring.fallback import LaneKeeper

        return LaneKeeper(vehicle=sim.vehicle)
    if name == "de5":
        import torch

        from workbench.models.driving import load_driver

        torch.set_num_threads(1)
        return load_driver(DE5)
    raise SystemExit(f"unknown driver '{name}' (expert, lanekeeper, de5)")


def drive_cell(driver: str, condition: str) -> dict:
    """One lap of `lake` by ``driver`` under ``condition``: the result's figures."""
    spec = EpisodeSpec(track="lake", condition=condition, speed=SPEEDS[driver], laps=1, seed=0)
    sim = build_simulator(spec, render=driver != "expert")
    started = time.perf_counter()
    result = run_episode(spec, _driver(driver, sim), simulator=sim)
    return {
        "driver": driver,
        "condition": spec.condition,
        "speed": spec.speed,
        "failures": result.failures,
        "failure_frames": list(result.failure_frames),
        "mean_abs_cte": round(result.mean_abs_cte, 4),
        "max_abs_cte": round(result.max_abs_cte, 4),
        "frames": result.frames,
        "laps": round(result.laps, 4),
        "truncated": result.truncated,
        "wall_s": round(time.perf_counter() - started, 1),
    }


def _path(out: Path, driver: str, condition: str) -> Path:
    return out / f"{driver}__{condition.replace(':', '-')}.json"


def cells(intensities: list[float]) -> list[str]:
    """The conditions of the table: nominal, then each fault at the highest intensity, each at
    the next, ... (so that a run cut short has the strongest column of every fault)."""
    ordered = sorted(intensities, reverse=True)
    return ["nominal"] + [f"{name}:{i:g}" for i in ordered for name in faults()]


def table(out: Path, drivers: list[str], intensities: list[float]) -> str:
    """The Markdown table of the cells found under ``out``."""

    def cell(driver: str, condition: str) -> str:
        path = _path(out, driver, condition)
        if not path.exists():
            return "-"
        figures = json.loads(path.read_text())
        return f"{figures['failures']} ({figures['mean_abs_cte']:.2f})"

    head = [f"{d} {i:g}" for d in drivers for i in intensities]
    lines = ["| fault | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    nominal = [cell(d, "nominal") for d in drivers for _ in intensities]
    lines.append("| nominal | " + " | ".join(nominal) + " |")
    for name in faults():
        row = [cell(d, f"{name}:{i:g}") for d in drivers for i in intensities]
        lines.append(f"| `{name}` | " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/fault_table"))
    parser.add_argument("--drivers", default="expert,lanekeeper,de5")
    parser.add_argument("--intensities", default="0.5,1")
    parser.add_argument("--table", action="store_true", help="print the table, drive nothing")
    parser.add_argument(
        "--reverse", action="store_true", help="drive the cells last first (a second process)"
    )
    args = parser.parse_args(argv)
    drivers = args.drivers.split(",")
    intensities = [float(v) for v in args.intensities.split(",")]
    if not args.table:
        args.out.mkdir(parents=True, exist_ok=True)
        for driver in drivers:
            order = cells(intensities)
            for condition in reversed(order) if args.reverse else order:
                path = _path(args.out, driver, condition)
                if path.exists():
                    continue
                figures = drive_cell(driver, condition)
                with atomic_output(path, "w") as handle:
                    handle.write(json.dumps(figures, indent=1) + "\n")
                print(
                    f"{driver:10s} {condition:22s} failures {figures['failures']:2d}  "
                    f"mean|cte| {figures['mean_abs_cte']:.2f} m  {figures['wall_s']:.0f} s",
                    flush=True,
                )
    print(table(args.out, drivers, intensities))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
