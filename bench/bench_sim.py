"""Simulator throughput on one core: rendering per condition, and a full closed-loop step.

    .venv/bin/python bench/bench_sim.py [--frames 400] [--track lake] [--faults]

Figures (median of 5 repeats, frames per CPU-second of this process, one thread, so that a
machine shared with other work still gives the one-core figure; the wall-clock rate of the
closed loop is printed beside it):
- render: ground-plane remap only (texture gather per mipmap level);
- frame: render + the condition's weather effects (what the driver sees);
- closed loop: expert act + physics + render + weather + JPEG encode + MCAP write of every
  channel, i.e. ``simulate`` end to end without the CLI start-up;
- physics only: the loop without rendering (what the expert-lap tests use);
- with ``--faults``, per camera/lens/road/mounting/timing fault at intensity 1: the simulator's
  step (physics + camera + the fault) over the nominal step, and the closed loop under that
  fault alone and as a ratio to a nominal run; each measurement paired with a nominal one
  right before it, median of 3 pairs of ``--frames`` frames.
Target: >= 300 frames/s for the closed-loop step in nominal weather (20 Hz is real time) and
>= 100 frames/s under the heaviest condition; a fault adds <= 2 ms to a frame and keeps the
closed loop >= 300 frames/s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2

cv2.setNumThreads(1)

from workbench.pipeline.simulate import simulate  # noqa: E402
from workbench.sim.campaign import RunSpec  # noqa: E402
from workbench.sim.conditions import parse_condition  # noqa: E402
from workbench.sim.drivers import ExpertDriver  # noqa: E402
from workbench.sim.episode import EpisodeSpec, build_simulator, run_episode  # noqa: E402
from workbench.sim.simulator import LaneKeepingSimulator  # noqa: E402
from workbench.sim.track import make_track  # noqa: E402
from workbench.sim.weather import EFFECTS, apply_weather  # noqa: E402

CONDITIONS = ("nominal", "fog:0.6", "rain:0.8", "snow:0.8", "night:1", "night:1+fog:0.5+rain:0.5")


def _median_rate(fn, frames: int, repeats: int = 5) -> float:
    """Frames per CPU-second of ``fn(frames)``, the median of ``repeats`` calls."""
    rates = []
    for _ in range(repeats):
        started = time.process_time()
        fn(frames)
        rates.append(frames / max(time.process_time() - started, 1e-9))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--track", default="lake")
    parser.add_argument("--faults", action="store_true", help="time every fault too")
    args = parser.parse_args()
    track = make_track(args.track)
    n = args.frames
    started = time.perf_counter()
    sim = LaneKeepingSimulator(track)
    print(
        f"track {args.track}: {track.length:.0f} m lap; texture "
        f"{sim.renderer.pyramid[0].shape[1]}x{sim.renderer.pyramid[0].shape[0]} texels, "
        f"built in {time.perf_counter() - started:.2f} s"
    )
    poses = [track.pose_at(i * 0.4) for i in range(n)]
    renderer = sim.renderer

    def render(k: int) -> None:
        for x, y, yaw in poses[:k]:
            renderer.render(x, y, yaw)

    render_rate = _median_rate(render, n)
    print(
        f"render (remap only)                 {render_rate:8.0f} frames/s  "
        f"({1000 / render_rate:.2f} ms)"
    )
    import numpy as np

    for text in CONDITIONS:
        intensities = parse_condition(text).intensities(0.0)
        maps = sim._maps

        def frame(k: int, intensities: dict = intensities, maps=maps) -> None:
            for i, (x, y, yaw) in enumerate(poses[:k]):
                apply_weather(
                    renderer.render(x, y, yaw), maps, intensities, np.random.default_rng([0, i])
                )

        rate = _median_rate(frame, n)
        print(f"frame  {text:28s} {rate:8.0f} frames/s  ({1000 / rate:.2f} ms)")

    with tempfile.TemporaryDirectory() as tmp:
        for text in ("nominal", "night:1+fog:0.5+rain:0.5"):
            rates, walls = [], []
            for r in range(3):
                spec = EpisodeSpec(track=args.track, condition=text, duration_s=n / 20.0)
                started = time.process_time()
                result = simulate(
                    RunSpec(f"bench{r}", "bench", "nominal", "expert", spec),
                    Path(tmp) / f"b{r}.mcap",
                )
                rates.append(result.episode.frames / (time.process_time() - started))
                walls.append(result.fps)
            size = (Path(tmp) / "b0.mcap").stat().st_size / n / 1024
            print(
                f"closed loop {text:23s} {statistics.median(rates):8.0f} frames/s  (expert + "
                f"physics + render + JPEG + MCAP; {size:.1f} KiB/frame; wall "
                f"{statistics.median(walls):.0f} frames/s)"
            )

    if args.faults:
        _faults(args.track, n)
    spec = EpisodeSpec(track=args.track, laps=3)
    physics = build_simulator(spec, render=False)
    started = time.process_time()
    result = run_episode(spec, ExpertDriver(physics.track), simulator=physics)
    rate = result.frames / (time.process_time() - started)
    print(
        f"physics only (3 laps, no camera)    {rate:8.0f} frames/s  "
        f"({result.frames} frames, {result.failures} failures)"
    )
    print(
        "real time at 20 Hz: the closed loop under the heaviest condition runs "
        f"{statistics.median(rates) / 20:.0f}x faster than real time"
    )


def _closed_loop_rate(track: str, condition: str, frames: int, folder: Path) -> float:
    """Frames per CPU-second of one recorded run (expert, JPEG, MCAP) under ``condition``."""
    spec = EpisodeSpec(track=track, condition=condition, duration_s=frames / 20.0)
    started = time.process_time()
    result = simulate(RunSpec("bench", "bench", "nominal", "expert", spec), folder / "f.mcap")
    return result.episode.frames / (time.process_time() - started)


def _cpu_ms(fn, frames: int) -> float:
    """CPU milliseconds per frame of one ``fn(frames)`` call."""
    started = time.process_time()
    fn(frames)
    return 1000 * (time.process_time() - started) / frames


def _faults(track: str, n: int, repeats: int = 3) -> None:
    """Per fault at intensity 1: the simulator step's cost over the nominal step's and the
    closed loop's rate, each fault run paired with a nominal run right before it (a machine
    shared with other work drifts between minutes; medians over ``repeats`` pairs)."""
    names = [name for name in EFFECTS if name not in ("fog", "rain", "snow", "night")]

    def stepping(condition: str):
        sim = LaneKeepingSimulator(make_track(track), parse_condition(condition))
        sim.reset(0)
        sim.step(0.0, 0.0)  # builds what a fault builds once (tilted camera, dirt, tables)

        def run(k: int) -> None:
            for _ in range(k):
                sim.step(0.02, 0.05)

        return run

    nominal = stepping("nominal")
    print(f"step   nominal (physics + camera)  {_cpu_ms(nominal, n):8.2f} ms")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name in names:
            faulty, condition = stepping(f"{name}:1"), f"{name}:1"
            extra, loops, ratios = [], [], []
            for _ in range(repeats):
                base = _cpu_ms(nominal, n)
                extra.append(_cpu_ms(faulty, n) - base)
                base_loop = _closed_loop_rate(track, "nominal", n, folder)
                loops.append(_closed_loop_rate(track, condition, n, folder))
                ratios.append(loops[-1] / base_loop)
            print(
                f"step   {condition:28s} {statistics.median(extra):+8.2f} ms over nominal  "
                f"closed loop {statistics.median(loops):6.0f} frames/s "
                f"({statistics.median(ratios):.2f} x the nominal run beside it)"
            )


if __name__ == "__main__":
    main()
