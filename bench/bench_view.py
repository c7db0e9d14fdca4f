#!/usr/bin/env python
"""How long ``workbench view`` takes to write the recording of a 1000-frame derived log.

    .venv/bin/python bench/bench_view.py [--frames 1000] [--fps 20]

The log has the channels of a scored sample log: 160x320 JPEG camera frames (textured, about
the size of simulator frames), steering, throttle, speed, brake, a fog ramp, CTE, off-track with
three failures, four scorers (two stochastic, with mean/variance fields) and a ThirdEye-like
80x160 PNG attention channel. Prints the time of each stage of ``view --save`` against the
duration of the run it replays (frames / fps), and, for scale, the same data logged frame by
frame with ``rr.log`` instead of the columnar ``send_columns`` (logging stage alone).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from workbench.io import LogReader, LogWriter, SimulationInfo, channels, read_frame_table  # noqa: E402


def make_log(path: Path, n: int, fps: float, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.integers(0, 255, (160, 320, 3), dtype=np.uint8), (0, 0), 3)
    off = np.zeros(n, bool)
    for onset in (n // 4, n // 2, 3 * n // 4):
        off[onset : onset + int(fps)] = True
    step = round(1e9 / fps)
    info = SimulationInfo(
        name="bench", benchmark="bench", role="anomalous", origin="bench", fps=fps
    )
    with LogWriter(path, info) as log:
        for i in range(n):
            t = i * step
            frame = np.roll(base, i, axis=1)
            log.camera(t, cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
            log.scalar(channels.STEERING, t, float(np.sin(i / 30)))
            log.scalar(channels.THROTTLE, t, 0.3)
            log.scalar(channels.SPEED, t, 8.0)
            log.scalar(channels.BRAKE, t, 0.0)
            log.condition(t, "fog", i / n)
            log.scalar(channels.CTE, t, 3.5 if off[i] else float(np.sin(i / 50)))
            log.flag(channels.OFF_TRACK, t, bool(off[i]))
            score = float(
                rng.gamma(2.0, 0.05)
                + (1.0 if np.any(off[i + int(fps) : i + 2 * int(fps)]) else 0.0)
            )
            log.score(
                "mcd",
                t,
                score,
                mean=float(np.sin(i / 30)),
                variance=score,
                std=score**0.5,
                n_samples=32,
            )
            log.score(
                "de5",
                t,
                score * 0.5,
                mean=float(np.sin(i / 30)),
                variance=score * 0.5,
                std=(score * 0.5) ** 0.5,
                n_samples=5,
            )
            log.score("thirdeye_avg", t, 0.2 + 0.1 * score)
            log.score("thirdeye_avg_grad", t, 0.05 * score)
            heat = cv2.applyColorMap(cv2.resize(frame[:, :, 0], (160, 80)), cv2.COLORMAP_JET)
            log.image(
                channels.attention_topic("thirdeye_avg"),
                t,
                cv2.imencode(".png", heat)[1].tobytes(),
                fmt="png",
            )


def _inputs(path: Path) -> tuple[object, list[bytes], list[bytes]]:
    table = read_frame_table(path)
    with LogReader(path) as log:
        jpegs = [data for batch in log.iter_camera(256) for data in batch.jpeg]
        heat = [
            data
            for batch in log.iter_camera(256, topic=channels.attention_topic("thirdeye_avg"))
            for data in batch.jpeg
        ]
    return table, jpegs, heat


def columnar(path: Path, rrd: Path) -> float:
    """Seconds of ``log_simulation`` alone (inputs already in memory), to an .rrd file."""
    from workbench.viz.recording import (
        ImageStream,
        SimulationView,
        build_blueprint,
        log_simulation,
        new_stream,
    )
    from workbench.viz.timeline import Threshold, ViewConfig

    table, jpegs, heat = _inputs(path)
    t_ns = table.df["t_ns"].to_numpy()
    start = time.perf_counter()
    rec = new_stream("columnar")
    rec.save(rrd, default_blueprint=build_blueprint(table.score_labels, ["thirdeye_avg"]))
    view = SimulationView(
        table,
        ImageStream([(t_ns, jpegs)]),
        {"thirdeye_avg": ImageStream([(t_ns, heat)])},
        {"mcd": Threshold(0.6, "bench"), "de5": Threshold(0.3, "bench")},
    )
    log_simulation(rec, view, ViewConfig())
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - start


def frame_by_frame(path: Path, rrd: Path) -> float:
    """Seconds to log the camera and four series one ``rr.log`` per frame (inputs in memory)."""
    import rerun as rr

    table, jpegs, _heat = _inputs(path)
    rows = list(table.df.iter_rows(named=True))
    start = time.perf_counter()
    rec = rr.RecordingStream("bench", recording_id="naive")
    rec.save(rrd)
    for i, row in enumerate(rows):
        rec.set_time("time", duration=np.timedelta64(row["t_ns"], "ns"))
        rec.set_time("frame", sequence=i)
        rec.log("camera/image", rr.EncodedImage(contents=jpegs[i], media_type="image/jpeg"))
        rec.log("driving/steering", rr.Scalars(row["steering"]))
        rec.log("driving/cte", rr.Scalars(row["cte"]))
        rec.log("scores/mcd", rr.Scalars(row["score:mcd"]))
        rec.log("scores/de5", rr.Scalars(row["score:de5"]))
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--fps", type=float, default=20.0)
    args = parser.parse_args()

    from workbench.pipeline.view import ViewRequest, view

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.mcap"
        make_log(log, args.frames, args.fps)
        duration = args.frames / args.fps
        size = log.stat().st_size / 1e6

        start = time.perf_counter()
        import rerun  # noqa: F401 - its import is part of what a `view` command pays

        import_s = time.perf_counter() - start
        start = time.perf_counter()
        read_frame_table(log)
        table_s = time.perf_counter() - start
        out = Path(tmp) / "bench.rrd"
        start = time.perf_counter()
        result = view(ViewRequest(logs=(log,), mode="save", out=out), quiet=True)
        view_s = time.perf_counter() - start
        columnar_s = columnar(log, Path(tmp) / "columnar.rrd")
        naive_s = frame_by_frame(log, Path(tmp) / "naive.rrd")

        rec = result.recordings[0]
        print(
            f"log: {args.frames} frames at {args.fps:g} Hz = {duration:.1f} s of driving, "
            f"{size:.1f} MB MCAP ({rec.images} camera + {sum(rec.attention_images.values())} "
            f"attention images, 4 scorers, {rec.failures} failures)"
        )
        print(f"import rerun:                  {import_s:6.2f} s")
        print(f"read frame table (part of view): {table_s:5.2f} s")
        print(
            f"view --save (whole command):   {view_s:6.2f} s -> "
            f"{out.stat().st_size / 1e6:.1f} MB .rrd"
        )
        print(
            f"  ratio to the recorded run:   {view_s / duration:6.3f}  "
            f"({duration / view_s:.0f}x faster than real time)"
        )
        print(f"  per frame:                   {1e3 * view_s / args.frames:6.2f} ms")
        print(f"logging alone, columnar (every series, attention, events): {columnar_s:.3f} s")
        print(
            f"logging alone, frame by frame with rr.log (camera + 4 series only): {naive_s:.3f} s "
            f"({naive_s / columnar_s:.1f}x the columnar logging of everything)"
        )


if __name__ == "__main__":
    main()
