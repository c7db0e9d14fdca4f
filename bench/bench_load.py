"""Scoring under load: each thread policy alone, next to a busy loop, next to another torch job.

    .venv/bin/python bench/bench_load.py [--frames 200] [--repeats 2] [--log sample_logs/x.mcap]

Three workloads, each timed as a fresh process:

- ``score``: ``workbench score LOG --scorer deep_ensemble`` (500 frames at batch 64), wall time
  of the whole command;
- ``monitor``: the online DE5 monitor in the closed loop (expert driver, batch 1), p50 and p99
  of its per-frame latency as the monitor itself reports them;
- ``simulate``: ``workbench simulate --driver <DE5>`` for ``--frames`` frames (the DE5 drives
  at batch 1), wall time.

Each runs under three thread policies (torch's default: 2 OpenMP threads that spin-wait; 2
threads that sleep, ``OMP_WAIT_POLICY=PASSIVE``; the CLI's default, 1 thread) and next to three
neighbours (none; a pure-Python busy loop; another torch process multiplying matrices with
torch's default threads, as another user's job would). The machine has 2 cores, so a fair share
next to one busy neighbour is 2x the quiet time. Repeats are interleaved and the minimum is
reported; ``uptime``'s load average is printed with the figures, since other users' work changes
them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

POLICIES = {  # the OpenMP environment of the measured process (the CLI leaves a set one alone)
    "2 threads, spin (torch default)": {"OMP_NUM_THREADS": "2"},
    "2 threads, passive": {"OMP_NUM_THREADS": "2", "OMP_WAIT_POLICY": "PASSIVE"},
    "1 thread, passive": {"OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"},
}
NEIGHBOURS = {
    "alone": None,
    "busy loop": "while True: pass",
    "torch process": "import torch\na = torch.randn(512, 512)\nwhile True: a @ a",
}
CLEAN = ("OMP_NUM_THREADS", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def environment(policy: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in CLEAN}
    return {**env, **policy}


def workbench(*args: str) -> list[str]:
    return [sys.executable, "-m", "workbench.cli.main", *args]


def timed(command: list[str], env: dict[str, str]) -> tuple[float, str]:
    started = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - started, done.stdout


def monitor_child(frames: int) -> None:
    """In a fresh process: the online DE5 monitor beside the expert for ``frames`` frames."""
    from workbench.threads import configure_openmp

    configure_openmp()  # as the CLI does (leaves a policy set by the parent alone)
    from workbench.monitoring.online import MonitorConfig, OnlineMonitor
    from workbench.scoring import parse_scorer_spec
    from workbench.sim.drivers import ExpertDriver
    from workbench.sim.episode import EpisodeSpec, build_simulator, run_episode

    spec = EpisodeSpec(duration_s=frames / 20.0)
    simulator = build_simulator(spec)
    scorer = parse_scorer_spec("deep_ensemble").build()
    monitor = OnlineMonitor(scorer, "de5", MonitorConfig(threshold=1.0))
    run_episode(spec, ExpertDriver(simulator.track), simulator=simulator, monitors=[monitor])
    print(json.dumps(monitor.report.to_dict()))


def measure(args: argparse.Namespace, policy: dict[str, str], tmp: Path) -> dict[str, float]:
    env = environment(policy)
    score_s, _ = timed(
        workbench(
            "score",
            str(args.log),
            "--scorer",
            "deep_ensemble",
            "--out",
            str(tmp / "scored"),
            "--force",
            "--scores-only",
            "-q",
        ),
        env,
    )
    _, out = timed([sys.executable, __file__, "--monitor-child", str(args.frames)], env)
    report = json.loads(out.strip().splitlines()[-1])
    simulate_s, _ = timed(
        workbench(
            "simulate",
            "--driver",
            str(args.de5),
            "--duration",
            str(args.frames / 20.0),
            "--out",
            str(tmp / "driven.mcap"),
            "-q",
        ),
        env,
    )
    return {
        "score_s": score_s,
        "monitor_p50_ms": report["latency_ms_p50"],
        "monitor_p99_ms": report["latency_ms_p99"],
        "simulate_s": simulate_s,
    }


def main() -> None:
    from workbench.resources import resolve_model, sample_logs_dir

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="monitor and simulate frames")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--log", type=Path, default=sample_logs_dir() / "nominal.mcap")
    parser.add_argument("--monitor-child", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.monitor_child:
        monitor_child(args.monitor_child)
        return
    args.de5 = resolve_model("sample:dave2-de5", None)
    best: dict[tuple[str, str], dict[str, float]] = {}
    print(f"load average before: {load_average()}", flush=True)
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        for repeat in range(args.repeats):
            for neighbour, code in NEIGHBOURS.items():
                busy = None if code is None else subprocess.Popen([sys.executable, "-c", code])
                try:
                    for name, policy in POLICIES.items():
                        figures = measure(args, policy, tmp)
                        key = (name, neighbour)
                        best[key] = {
                            k: min(v, best.get(key, {}).get(k, float("inf")))
                            for k, v in figures.items()
                        }
                        print(f"repeat {repeat} {name:32s} {neighbour:14s} {figures}", flush=True)
                finally:
                    if busy is not None:
                        busy.kill()
                        busy.wait()
    print(f"\nload average after: {load_average()}  (minimum of {args.repeats} repeats)")
    print(
        f"{'policy':32s} {'neighbour':14s} {'score s':>8s} {'x alone':>8s} {'p50 ms':>8s} "
        f"{'p99 ms':>8s} {'simulate s':>11s} {'x alone':>8s}"
    )
    for (name, neighbour), figures in best.items():
        alone = best[name, "alone"]
        print(
            f"{name:32s} {neighbour:14s} {figures['score_s']:8.2f} "
            f"{figures['score_s'] / alone['score_s']:8.2f} {figures['monitor_p50_ms']:8.2f} "
            f"{figures['monitor_p99_ms']:8.2f} {figures['simulate_s']:11.2f} "
            f"{figures['simulate_s'] / alone['simulate_s']:8.2f}"
        )


if __name__ == "__main__":
    main()
