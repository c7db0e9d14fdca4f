"""How well the ``lanekeeper`` fallback drives on its own: whole laps at the safe speed, one per
condition, with the lane keeper steering from the camera frame (no network, no monitor).

    .venv/bin/python scripts/lanekeeper_lap.py [--track lake] [--speed 3] [--conditions ...]

Prints per condition: failures (off-track onsets), mean and largest |cross-track error|, laps
covered, frames, and the share of frames on which it found too few marking points and steered on
its previous lane estimate.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.monitoring.fallback import LaneKeeper
from workbench.sim.episode import EpisodeSpec, run_episode

DEFAULT_CONDITIONS = ("nominal", "fog:0.6", "fog:1", "snow:0.6", "snow:1", "night:0.8", "rain:1")


class _Counting(LaneKeeper):
    """The lane keeper, counting the frames on which it kept its previous fit."""

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self.blind = self.frames = 0

    def act(self, obs) -> float:
        steering = super().act(obs)
        self.frames += 1
        self.blind += int(self.found < 12)
        return steering


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--track", default="lake")
    parser.add_argument("--speed", type=float, default=3.0, help="cruise speed, m/s")
    parser.add_argument("--laps", type=float, default=1.0)
    parser.add_argument("--conditions", nargs="+", default=list(DEFAULT_CONDITIONS))
    args = parser.parse_args(argv)
    print(
        "condition   failures  mean|cte| m  max|cte| m  laps  frames  blind %  wall s", flush=True
    )
    for condition in args.conditions:
        started = time.perf_counter()
        spec = EpisodeSpec(track=args.track, condition=condition, speed=args.speed, laps=args.laps)
        keeper = _Counting()
        result = run_episode(spec, keeper)
        print(
            f"{condition:<11} {result.failures:>8}  {result.mean_abs_cte:>11.3f}"
            f"  {result.max_abs_cte:>10.2f}  {result.laps:>4.2f}  {result.frames:>6}"
            f"  {100 * keeper.blind / max(keeper.frames, 1):>7.1f}"
            f"  {time.perf_counter() - started:>6.1f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
