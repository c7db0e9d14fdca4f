"""Write sample_logs/udacity-example/: a Udacity-simulator-style log folder for the README's
`workbench ingest udacity` example.

It is six seconds of a workbench simulation log exported in the 21-column driving_log.csv
form of the ICST'24 replication package, with Windows image paths as that simulator writes
them on Windows and timestamped image names; the JPEG bytes are the recorded ones.

    .venv/bin/python scripts/make_udacity_example.py [sample_logs/mutant.mcap] \\
        [--start 250] [--frames 120]
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from datetime import datetime, timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.io import LogReader, read_frame_table

HEADER = [
    "frameId", "model", "anomaly_detector", "threshold", "sim_name", "lap", "waypoint", "loss",
    "uncertainty", "cte", "steering_angle", "throttle", "speed", "brake", "crashed", "distance",
    "time", "ang_diff", "center", "tot_OBEs", "tot_crashes",
]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("log", nargs="?", default="sample_logs/mutant.mcap")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument(
        "--start",
        type=int,
        default=250,
        help="first frame (the default window holds the mutant's failure)",
    )
    parser.add_argument("--out", default="sample_logs/udacity-example")
    args = parser.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    (out / "IMG").mkdir(parents=True)
    source = read_frame_table(args.log)
    table = source.df.slice(args.start, args.frames)
    model, track = source.simulation.driving_model, source.simulation.track
    with LogReader(args.log) as reader:
        jpegs = [j for batch in reader.iter_camera(64) for j in batch.jpeg][
            args.start : args.start + args.frames
        ]
    start = datetime(2021, 2, 3, 12, 0, 0)
    rows, obes, distance = [], 0, 0.0
    previous = False
    for i, (row, jpeg) in enumerate(zip(table.iter_rows(named=True), jpegs, strict=True)):
        moment = start + timedelta(microseconds=row["t_ns"] // 1000)
        name = moment.strftime("%Y_%m_%d_%H_%M_%S_") + f"{moment.microsecond // 1000:03d}.jpg"
        (out / "IMG" / name).write_bytes(jpeg)
        crashed = bool(row["off_track"])
        obes += int(crashed and not previous)
        previous = crashed
        distance += row["speed"] / 20.0
        rows.append([
            i, model, "none", 0, track, 1, i, 0.0, 0.0, round(row["cte"], 4),
            round(row["steering"], 5), round(row["throttle"], 4), round(row["speed"] * 2.23694, 3),
            round(row["brake"], 4), int(crashed), round(distance, 2),
            row["t_ns"] // 1_000_000_000, 0.0, f"C:\\Users\\tester\\udacity-sim\\IMG\\{name}",
            obes, obes,
        ])  # fmt: skip
    with open(out / "driving_log.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(HEADER)
        writer.writerows(rows)
    print(f"wrote {out}: {len(rows)} frames")


if __name__ == "__main__":
    main()
