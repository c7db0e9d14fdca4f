"""Failures per condition and per driving model of a recorded campaign folder.

    .venv/bin/python scripts/campaign_failures.py out/benchmark

Reads each log's ``simulation`` and ``episode`` metadata records (no frames are decoded) and
prints one row per (role, driving model, condition) with runs, frames and failures (off-track
onsets), then the totals.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.io import LogReader  # noqa: E402


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "out/benchmark")
    rows: dict[tuple[str, str, str], list[int]] = defaultdict(lambda: [0, 0, 0])
    for path in sorted(folder.glob("*.mcap")):
        with LogReader(path) as log:
            info = log.simulation()
            episode = log.metadata().get("episode", {})
        failures = int(json.loads(episode.get("failures", "0")))
        frames = int(json.loads(episode.get("frames", "0")))
        row = rows[(info.role, info.driving_model, info.condition)]
        row[0] += 1
        row[1] += frames
        row[2] += failures
    print(
        f"{'role':10s} {'driving model':32s} {'condition':18s} "
        f"{'runs':>4s} {'frames':>7s} {'failures':>8s}"
    )
    total = [0, 0, 0]
    for (role, model, condition), (runs, frames, failures) in sorted(rows.items()):
        print(f"{role:10s} {model:32s} {condition:18s} {runs:4d} {frames:7d} {failures:8d}")
        total = [total[0] + runs, total[1] + frames, total[2] + failures]
    print(f"{'total':62s} {total[0]:4d} {total[1]:7d} {total[2]:8d}")


if __name__ == "__main__":
    main()
