"""Factories of tiny synthetic data shared by the tests of every area.

``make_jpeg`` makes real JPEG bytes with OpenCV; ``write_log`` writes a real simulation log
through the workbench's own writer; ``write_udacity_log`` writes a Udacity-style folder in any
of the CSV variants; ``rerun_mcap_check`` runs the rerun CLI's MCAP validator.
"""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from workbench.io import LogWriter, SimulationInfo
from workbench.io import channels as ch
from workbench.io.udacity import ICSE20, ORIGINAL, UQ21, VARIANTS

REPO = Path(__file__).resolve().parents[1]
SHARED_ICST2024 = REPO / ".." / "shared" / "icst2024"


def make_jpeg(seed: int = 0, height: int = 16, width: int = 32, quality: int = 90) -> bytes:
    """Real JPEG bytes of a small random image (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, size=(height, width, 3), dtype=np.uint8)
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return data.tobytes()


@dataclass
class Simulation:
    """An in-memory simulation to be written as a log."""

    n_frames: int = 60
    fps: float = 20.0
    onsets: Sequence[int] = ()
    off_track_frames: int = 20  # how long each failure keeps the flag up
    name: str = "sim"
    benchmark: str = "bench"
    role: str = "anomalous"
    scores: dict[str, np.ndarray] = field(default_factory=dict)
    image_shape: tuple[int, int] = (16, 32)
    distinct_frames: int = 8  # camera images cycle through this many (real scorers want more)
    seed: int = 0
    off_track_channel: bool = True  # False: a log that records no /track/off_track at all
    episode_record: bool = False  # True: an `episode` metadata record as the simulator writes

    @property
    def t_ns(self) -> np.ndarray:
        return np.round(np.arange(self.n_frames) * 1e9 / self.fps).astype(np.int64)

    @property
    def off_track(self) -> np.ndarray:
        flags = np.zeros(self.n_frames, dtype=bool)
        for onset in self.onsets:
            flags[onset : onset + self.off_track_frames] = True
        return flags

    @property
    def steering(self) -> np.ndarray:
        return 0.5 * np.sin(np.arange(self.n_frames) / 7.0)

    @property
    def cte(self) -> np.ndarray:
        return np.linspace(-1.0, 1.0, self.n_frames)


def make_simulation(**kwargs) -> Simulation:
    """``make_simulation(n_frames=60, onsets=[40])``."""
    return Simulation(**kwargs)


def write_log(path: Path, sim: Simulation) -> Path:
    """Write ``sim`` as a real MCAP log at ``path`` with every contract channel."""
    info = SimulationInfo(
        name=sim.name,
        benchmark=sim.benchmark,
        role=sim.role,
        origin="test-factory",
        fps=sim.fps,
        seed=sim.seed,
    )
    frames = [
        make_jpeg(sim.seed * 100_003 + i, *sim.image_shape)
        for i in range(min(sim.n_frames, sim.distinct_frames))
    ]
    with LogWriter(path, info) as log:
        log.condition(
            0, "nominal" if sim.role == "nominal" else "fog", 0.0 if sim.role == "nominal" else 0.5
        )
        for i, (t, steer, cte, off) in enumerate(
            zip(sim.t_ns, sim.steering, sim.cte, sim.off_track, strict=True)
        ):
            log.camera(int(t), frames[i % len(frames)])
            log.scalar(ch.STEERING, int(t), float(steer))
            log.scalar(ch.THROTTLE, int(t), 0.3)
            log.scalar(ch.SPEED, int(t), 8.0)
            log.scalar(ch.CTE, int(t), float(cte))
            if sim.off_track_channel:
                log.flag(ch.OFF_TRACK, int(t), bool(off))
            for label, values in sim.scores.items():
                log.score(label, int(t), float(values[i]))
        if sim.episode_record:
            log.metadata("episode", {"frames": str(sim.n_frames), "failures": str(len(sim.onsets))})
    return path


# -- Udacity-style logs -------------------------------------------------------------------------

# Headers as the simulators spell them (a variant not listed gets its normalised column names).
UDACITY_HEADERS = {
    "original": list(ORIGINAL),
    "icse20": [
        "FrameId", "Self Driving Model", "Anomaly Detector", "Threshold", "Track Name",
        "Lap Number", "Check Point", "Loss", "Steering Angle", "Throttle", "Brake", "Speed",
        "Crashed", "center", "Tot OBEs", "Tot Crashes",
    ],
    "uq21": [
        "frameId", "model", "anomaly_detector", "threshold", "sim_name", "lap", "waypoint", "loss",
        "uncertainty", "cte", "steering_angle", "throttle", "speed", "brake", "crashed", "distance",
        "time", "ang_diff", "center", "tot_OBEs", "tot_crashes",
    ],
}  # fmt: skip
assert [c for c in UDACITY_HEADERS["icse20"]] and len(UDACITY_HEADERS["icse20"]) == len(ICSE20)
assert len(UDACITY_HEADERS["uq21"]) == len(UQ21)


def image_name(i: int, style: str, offset_ms: int = 0) -> str:
    """Udacity image names: timestamped (``center_2016_12_01_13_30_48_287.jpg``) or plain.

    ``offset_ms`` moves a timestamped name's clock (a second recording session appended to the
    same CSV starts earlier or minutes later)."""
    if style == "timestamped":
        ms = 13 * 3_600_000 + 30 * 60_000 + 48_000 + i * 50 + offset_ms  # 20 fps
        h, m, sec = ms // 3_600_000, ms // 60_000 % 60, ms // 1000 % 60
        return f"center_2016_12_01_{h:02d}_{m:02d}_{sec:02d}_{ms % 1000:03d}.jpg"
    if style == "fork":
        ms = i * 50
        return f"2021_02_03_12_00_{ms // 1000:02d}_{ms % 1000:03d}.jpg"
    return f"frame_{i:05d}.jpg"


def write_udacity_log(
    folder: Path,
    variant: str = "original",
    n_frames: int = 12,
    *,
    header: bool = True,
    names: str = "timestamped",
    path_style: str = "absolute",
    crashed: Sequence[int] = (),
    seconds_per_row: Sequence[int] | None = None,
    sessions: Sequence[tuple[int, int]] = (),
) -> Path:
    """Write ``folder/driving_log.csv`` and ``folder/IMG/*.jpg``; returns the folder.

    ``path_style``: ``absolute`` (a path of another machine), ``relative`` (``IMG/x.jpg``),
    ``windows`` (``C:\\Users\\...\\IMG\\x.jpg``) or ``windows-spaces`` (folders with spaces,
    as a Windows user's profile and recording folders often have). ``crashed``: rows whose
    crashed flag is 1. ``sessions``: ``(first_row, offset_ms)`` pairs: from ``first_row`` on,
    timestamped names are moved by ``offset_ms`` (a second recording session in the same CSV).
    """
    img = folder / "IMG"
    img.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(n_frames):
        offset = next((ms for first, ms in sorted(sessions, reverse=True) if i >= first), 0)
        name = image_name(i, names, offset)
        (img / name).write_bytes(make_jpeg(i))
        recorded = {
            "absolute": f"/home/someone/udacity/IMG/{name}",
            "relative": f"IMG/{name}",
            "windows": f"C:\\Users\\someone\\sim\\IMG\\{name}",
            "windows-spaces": f"C:\\Users\\Some One\\Udacity Sim\\My Runs\\IMG\\{name}",
        }[path_style]
        crash = int(i in crashed)
        values = {  # every column of every variant (VARIANTS), by its normalised name
            "center": recorded,
            "left": recorded.replace("center", "left"),
            "right": recorded.replace("center", "right"),
            "steering": round(0.1 * np.sin(i), 4),
            "throttle": 0.3,
            "brake": 0.0,
            "speed": 25.1,
            "cte": 0.05 * i,
            "crashed": crash,
            "time": seconds_per_row[i] if seconds_per_row is not None else i // 5,
            "frame_id": i,
            "self_driving_model": "dave2",
            "model": "dave2",
            "anomaly_detector": "none",
            "threshold": 0,
            "track_name": "track1",
            "sim_name": "track1",
            "lap_number": 1,
            "lap": 1,
            "check_point": i,
            "waypoint": i,
            "loss": 0.0,
            "uncertainty": 0.001,
            "distance": 1.0 * i,
            "ang_diff": 0.0,
            "tot_obes": 0,
            "tot_crashes": crash,
        }
        rows.append([values[column] for column in VARIANTS[variant]])
    with open(folder / "driving_log.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        if header:
            writer.writerow(UDACITY_HEADERS.get(variant, VARIANTS[variant]))
        writer.writerows(rows)
    return folder


def rerun_mcap_check(path: Path) -> subprocess.CompletedProcess:
    """Run ``rerun mcap check`` (the CLI in the rerun-sdk wheel) on ``path``."""
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun, "the rerun CLI (rerun-sdk) is not installed"
    return subprocess.run(
        [rerun, "mcap", "check", str(path)], capture_output=True, text=True, timeout=120
    )
