#!/usr/bin/env python
"""Render a screenshot of the rerun viewer showing logs, headless (for docs/images/viewer.png).

    .venv/bin/python scripts/screenshot_viewer.py LOG.mcap... --out docs/images/viewer.png \
        [--at SECONDS] [--confidence 0.999] [--results DIR] [--size 1600x900] [--pair]

Steps: ``workbench view --save`` writes an ``.rrd``; the native rerun viewer is started on a
virtual X display (``Xvfb``, started here when ``$DISPLAY`` is unset) with Mesa's software Vulkan
driver (lavapipe), bound to 127.0.0.1; the viewer is driven over gRPC with
``rerun.experimental.ViewerClient``: open the files, show the first anomalous log with the time
cursor just after its first warning inside a detection window (else its first warning, else its
first failure; or ``--at``), pause, save a screenshot. With ``--pair`` the two logs are one
recording (``view --pair``, lined up by distance driven) and the cursor goes to the same moment
of the first log on the distance timeline. Every process started here is stopped at the end.

Needs (Debian/Ubuntu): ``apt-get install -y xvfb mesa-vulkan-drivers libvulkan1 xdotool``
(``xdotool`` optional: it parks the pointer so that no hover tooltip hides the plots).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LAVAPIPE = "/usr/share/vulkan/icd.d/lvp_icd.x86_64.json"


def _start_xvfb(width: int, height: int, env: dict[str, str]) -> subprocess.Popen | None:
    if env.get("DISPLAY"):
        return None
    if shutil.which("Xvfb") is None:
        sys.exit("no $DISPLAY and no Xvfb: apt-get install -y xvfb mesa-vulkan-drivers libvulkan1")
    # A display number nobody uses (Xvfb refuses a taken one: try the next).
    for number in range(90, 130):
        if Path(f"/tmp/.X11-unix/X{number}").exists() or Path(f"/tmp/.X{number}-lock").exists():
            continue
        xvfb = subprocess.Popen(
            ["Xvfb", f":{number}", "-screen", "0", f"{width}x{height}x24", "-nolisten", "tcp"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(1.5)
        if xvfb.poll() is None:
            env["DISPLAY"] = f":{number}"
            return xvfb
    sys.exit("could not start Xvfb on any display from :90 to :129")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "viewer.png")
    parser.add_argument(
        "--at", type=float, default=None, help="time (s) to show; default: first alarm"
    )
    parser.add_argument("--confidence", type=float, default=0.999)
    parser.add_argument("--results", type=Path, default=None)
    parser.add_argument(
        "--scorers", default=None, help="comma-separated scorer labels to show (default: all)"
    )
    parser.add_argument("--size", default="1600x900", help="window size in points")
    parser.add_argument("--pair", action="store_true", help="two logs side by side (view --pair)")
    parser.add_argument(
        "--settle", type=float, default=20.0, help="seconds to let the software renderer draw"
    )
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))

    from workbench.pipeline.view import ViewRequest, view
    from workbench.viz.timeline import ViewConfig, build_timeline
    from workbench.viz.viewer import free_port, rerun_executable, wait_for_port

    work = Path(tempfile.mkdtemp(prefix="viewer-shot-"))
    result = view(
        ViewRequest(
            logs=tuple(args.logs),
            out=work / "rrd",
            results=args.results,
            config=ViewConfig(confidence=args.confidence),
            scorers=None if args.scorers is None else tuple(args.scorers.split(",")),
            pair=args.pair,
        ),
        quiet=True,
    )
    from workbench.io import read_frame_table
    from workbench.viz.recording import recording_id

    logged = list(zip(args.logs, result.recordings, strict=True))
    anomalous = [(p, r) for p, r in logged if r.role == "anomalous"] or logged
    path, rec = anomalous[0]
    shown = recording_id(rec.name)
    df = read_frame_table(path).df
    at = args.at
    if at is None:
        timeline = build_timeline(df, rec.thresholds, ViewConfig(confidence=args.confidence))
        # The moment worth a picture: a warning inside a detection window (it predicts the
        # failure that follows), else the first warning, else the first failure.
        window = timeline.in_window(df.height)
        alarms = sorted(int(s) for v in timeline.alarms.values() for s in np.flatnonzero(v))
        predicting = [f for f in alarms if window[f]]
        frame = (predicting or alarms or [int(f) for f in timeline.onsets] or [df.height // 2])[0]
        at = float(df["t_ns"][frame]) / 1e9 + 0.25
    print(f"showing {rec.name} at t = {at:.2f} s")
    cursor: dict = {"timeline": "time", "duration": at}
    if args.pair:
        from workbench.viz.pair import pair_layout
        from workbench.viz.timeline import odometer_m

        tables = [read_frame_table(p) for p in args.logs]
        layout = pair_layout(tables, [p.parent.name for p in args.logs], [], "distance")
        shown = recording_id(layout.name)
        distance = odometer_m(df["t_ns"].to_numpy(), df["speed"].fill_null(np.nan).to_numpy())
        frame = int(np.searchsorted(df["t_ns"].to_numpy(), at * 1e9))
        cursor = {"timeline": "distance_cm", "sequence": round(distance[frame] * 100)}

    env = dict(os.environ)
    env.setdefault("XDG_RUNTIME_DIR", str(work))
    if Path(LAVAPIPE).exists():
        env.setdefault("VK_ICD_FILENAMES", LAVAPIPE)
    xvfb = _start_xvfb(width, height, env)
    port = free_port()
    viewer = subprocess.Popen(
        [
            rerun_executable(),
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
            "--window-size",
            args.size,
            "--hide-welcome-screen",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(work / "viewer.log", "w"),  # noqa: SIM115 - closed with the process
    )
    try:
        wait_for_port(port, timeout_s=60, process=viewer)
        if shutil.which("xdotool"):
            subprocess.run(
                ["xdotool", "mousemove", str(width - 2), str(height - 2)], env=env, check=False
            )
        from rerun.experimental import ViewerClient

        client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
        client.open([str(p) for p in result.outputs])
        deadline = time.monotonic() + 60
        problem: Exception | None = None
        while time.monotonic() < deadline:
            try:
                # Show the anomalous recording (the viewer opens the first file's).
                # Files opened this way load through the viewer's catalog, which renames the
                # application part of the store id; the recording id is kept.
                (target,) = [r for r in client.get_state().recordings if r.store_id.endswith(shown)]
                client.set_location(target.location)
                client.set_time(**cursor, play_state="paused", recording=target.store_id)
                break
            except Exception as error:  # noqa: BLE001 - the recording may still be loading
                problem = error
                time.sleep(1.0)
        else:
            print(f"could not select the recording and time in the viewer: {problem!r}")
            return 1
        time.sleep(args.settle)
        shot = work / "shot.png"
        for _attempt in range(3):
            try:
                client.save_screenshot(str(shot))
                break
            except Exception as error:  # noqa: BLE001 - a slow software frame can miss the 15 s
                print(f"screenshot attempt failed: {error}")
        if not shot.exists():
            print((work / "viewer.log").read_text()[-2000:])
            return 1
        args.out.parent.mkdir(parents=True, exist_ok=True)
        # The viewer renders at 2 pixels per point; halve it for the README.
        import cv2

        image = cv2.imread(str(shot))
        if image.shape[1] > width:
            image = cv2.resize(
                image,
                (width, round(image.shape[0] * width / image.shape[1])),
                interpolation=cv2.INTER_AREA,
            )
        # A 256-colour palette keeps the UI crisp at a third of the bytes.
        from PIL import Image

        palette = Image.fromarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB)).quantize(
            colors=256, method=Image.Quantize.MEDIANCUT
        )
        palette.save(args.out, optimize=True)
        print(f"wrote {args.out} ({image.shape[1]}x{image.shape[0]})")
        return 0
    finally:
        for process in (viewer, xvfb):
            if process is not None and process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()


if __name__ == "__main__":
    raise SystemExit(main())
