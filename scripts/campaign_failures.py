"""Failures of a recorded campaign folder: per set, condition, speed and track, the campaign's
counts, and the condition's intensity at each failure of the ramped runs.

    .venv/bin/python scripts/campaign_failures.py out/benchmark [--markdown]

A run's set is its name up to the first ``-`` (the benchmark campaign names its runs
``nominal-...``, ``ramp-...``, ``fixed-...``, ``grip-...``, ``mutant-...``). Failures and frames
come from each log's ``episode`` record; the intensities at the failures of ramped runs from the
``/sim/condition`` and ``/track/off_track`` channels (no camera frame is decoded).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.contract import onset_frames
from workbench.io import LogReader, read_frame_table
from workbench.sim.conditions import parse_condition


@dataclass(frozen=True)
class Run:
    """One recorded run of the campaign."""

    name: str
    set: str
    role: str
    model: str
    track: str
    direction: str
    speed: float
    condition: str
    frames: int
    failures: int
    intensities: tuple[float, ...]  # at each failure onset (ramped runs only)


def read_run(path: Path) -> Run:
    """The run of one log, from its metadata (and, when its condition is ramped, its
    condition and off-track channels)."""
    with LogReader(path) as log:
        info = log.simulation()
        episode = log.metadata().get("episode", {})
    spec = info.extra.get("spec", {})
    intensities: tuple[float, ...] = ()
    if parse_condition(info.condition).ramped:
        df = read_frame_table(path).df
        onsets = onset_frames(df["off_track"].fill_null(False).to_numpy())
        level = df["condition_intensity"].to_numpy()
        intensities = tuple(float(level[i]) for i in onsets)
    return Run(
        name=info.name,
        set=info.name.split("-", 1)[0],
        role=info.role,
        model=info.driving_model,
        track=info.track,
        direction=str(spec.get("direction", "normal")),
        speed=float(spec.get("speed", 0.0)),
        condition=info.condition,
        frames=int(json.loads(episode.get("frames", "0"))),
        failures=int(json.loads(episode.get("failures", "0"))),
        intensities=intensities,
    )


def _table(header: list[str], rows: list[list[object]], markdown: bool) -> None:
    if markdown:
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for row in rows:
            print("| " + " | ".join(str(c) for c in row) + " |")
    else:
        widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
        print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
        for row in rows:
            print("  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)))
    print()


def summary(runs: list[Run]) -> dict[str, float]:
    """The campaign's counts: runs, failures, the median failures of a failing run, and the
    share of anomalous runs without a failure."""
    failing = [r.failures for r in runs if r.failures]
    anomalous = [r for r in runs if r.role == "anomalous"]
    return {
        "runs": len(runs),
        "nominal runs": sum(r.role == "nominal" for r in runs),
        "anomalous runs": len(anomalous),
        "frames": sum(r.frames for r in runs),
        "failures": sum(r.failures for r in runs),
        "failing runs": len(failing),
        "median failures of a failing run": statistics.median(failing) if failing else 0,
        "anomalous runs without failure": sum(r.failures == 0 for r in anomalous),
        "share of anomalous runs without failure": round(
            sum(r.failures == 0 for r in anomalous) / max(len(anomalous), 1), 3
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default="out/benchmark", type=Path)
    parser.add_argument("--markdown", action="store_true", help="Markdown tables")
    args = parser.parse_args()
    runs = [read_run(p) for p in sorted(args.folder.glob("*.mcap"))]
    if not runs:
        raise SystemExit(f"{args.folder}: no .mcap logs")
    md = args.markdown
    per_set: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        per_set[run.set].append(run)
    rows = [
        [s, len(rs), sum(r.frames for r in rs), sum(r.failures for r in rs),
         sum(r.failures > 0 for r in rs)]
        for s, rs in per_set.items()
    ]  # fmt: skip
    _table(["set", "runs", "frames", "failures", "failing runs"], rows, md)
    cells: dict[tuple[str, str, float, str], list[int]] = defaultdict(list)
    for run in runs:
        cells[(run.set, run.condition, run.speed, run.track)].append(run.failures)
    rows = [
        [s, c, f"{v:g}", t, len(f), sum(f), " ".join(str(x) for x in f)]
        for (s, c, v, t), f in sorted(cells.items())
    ]
    _table(["set", "condition", "speed", "track", "runs", "failures", "per run"], rows, md)
    ramped = [r for r in runs if r.intensities or parse_condition(r.condition).ramped]
    rows = [
        [r.name, r.condition, f"{r.speed:g}", r.failures,
         " ".join(f"{i:.2f}" for i in r.intensities) or "-"]
        for r in ramped
    ]  # fmt: skip
    if rows:
        header = ["ramped run", "condition", "speed", "failures", "intensity at each failure"]
        _table(header, rows, md)
    _table(["count", "value"], [[k, v] for k, v in summary(runs).items()], md)


if __name__ == "__main__":
    main()
