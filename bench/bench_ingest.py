"""Ingest throughput against a bare mcap write of the same JPEG bytes, in one run.

    .venv/bin/python bench/bench_ingest.py [--frames 2000]

Repeats are interleaved and the best of each is compared (other processes on a shared machine
only ever slow a run down); the ratio of the medians is printed beside it.

The bare write is the upper bound: one channel, the JPEG bytes already in memory, no CSV, no
protobuf wrapping, no scalar channels. Ingest parses the CSV, reads every image file, wraps it in
a foxglove.CompressedImage and writes the scalar channels too. Target: ratio >= 0.5.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2
import numpy as np

from tests.factories import write_udacity_log
from workbench.pipeline.ingest import UdacityIngestConfig, ingest_udacity


def camera_like_jpeg(i: int) -> bytes:
    """A 160x320 frame with structure (so JPEG sizes are realistic, ~10 KB)."""
    rng = np.random.default_rng(i)
    image = np.zeros((160, 320, 3), np.uint8)
    image[:70] = (200, 160, 120)
    image[70:] = (80, 120, 70)
    cv2.fillPoly(image, [np.array([[140, 70], [180, 70], [300, 160], [20, 160]])], (90, 90, 90))
    image = cv2.add(image, rng.integers(0, 25, image.shape, dtype=np.uint8))
    return cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()


def bare_write(path: Path, jpegs: list[bytes]) -> float:
    from mcap.writer import CompressionType, Writer

    start = time.perf_counter()
    with open(path, "wb") as handle:
        writer = Writer(handle, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD)
        writer.start()
        schema = writer.register_schema("raw", "", b"")
        channel = writer.register_channel("/camera/front", "jpeg", schema)
        for i, data in enumerate(jpegs):
            writer.add_message(
                channel, log_time=i * 50_000_000, publish_time=i * 50_000_000, data=data, sequence=i
            )
        writer.finish()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folder = write_udacity_log(
            root / "sim", "uq21", args.frames, names="fork", crashed=range(100, 140)
        )
        jpegs = []
        for path in sorted((folder / "IMG").iterdir()):
            data = camera_like_jpeg(len(jpegs))
            path.write_bytes(data)
            jpegs.append(data)
        ingest_times, bare_times = [], []
        for _ in range(args.repeats):  # interleaved so that machine noise hits both alike
            bare_times.append(bare_write(root / "bare.mcap", jpegs))
            start = time.perf_counter()
            # force: each repeat replaces the log of the one before
            config = UdacityIngestConfig(force=True)
            ingest_udacity(folder, root / "ingest.mcap", config, quiet=True)
            ingest_times.append(time.perf_counter() - start)
        # the best of the interleaved repeats: other processes only ever slow a run down
        bare, ingest = min(bare_times), min(ingest_times)
        median = statistics.median(bare_times) / statistics.median(ingest_times)
        size = sum(len(j) for j in jpegs) / len(jpegs) / 1e3
        print(f"frames: {args.frames} (mean JPEG {size:.1f} KB), repeats: {args.repeats}")
        print(f"bare mcap write : {args.frames / bare:9.0f} frames/s")
        print(
            f"workbench ingest: {args.frames / ingest:9.0f} frames/s  "
            "(CSV + files + protobuf + 6 scalar channels)"
        )
        print(
            f"ratio ingest/bare: {bare / ingest:.2f} best of {args.repeats} (target >= 0.50); "
            f"{median:.2f} of the medians"
        )
        print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
