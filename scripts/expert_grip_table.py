"""Failures of the expert per lap by condition and speed: where the grip, not the camera, ends
the run (the expert steers from the true centreline, so every failure here is the physics').

    .venv/bin/python scripts/expert_grip_table.py [--track twisty] [--direction normal]
        [--speeds 6,7,8,9,10,11,12]
        [--conditions "nominal;rain:0.5;rain:1;snow:0.3;snow:0.5;snow:0.7;snow:1"]

One lap per cell, seed 0, physics only (no camera). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.sim import EpisodeSpec, ExpertDriver, build_simulator, run_episode


def expert_failures(
    track: str, condition: str, speed: float, direction: str = "normal", laps: float = 1.0
) -> int:
    """Failures of the expert in ``laps`` laps of ``track`` at ``speed`` under ``condition``."""
    spec = EpisodeSpec(
        track=track, condition=condition, speed=speed, direction=direction, laps=laps
    )
    sim = build_simulator(spec, render=False)
    return run_episode(spec, ExpertDriver(sim.track, vehicle=sim.vehicle), simulator=sim).failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--track", default="twisty")
    parser.add_argument("--direction", default="normal", choices=["normal", "reverse"])
    parser.add_argument("--speeds", default="6,7,8,9,10,11,12")
    parser.add_argument(
        "--conditions", default="nominal;rain:0.5;rain:1;snow:0.3;snow:0.5;snow:0.7;snow:1"
    )
    args = parser.parse_args()
    speeds = [float(v) for v in args.speeds.split(",")]
    title = args.track if args.direction == "normal" else f"{args.track} (reverse)"
    print(f"| {title} | " + " | ".join(f"{v:g} m/s" for v in speeds) + " |")
    print("|---" * (len(speeds) + 1) + "|")
    for condition in args.conditions.split(";"):
        cells = [str(expert_failures(args.track, condition, v, args.direction)) for v in speeds]
        print(f"| {condition} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
