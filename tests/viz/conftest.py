"""Factories for the viewer tests: tiny synthetic derived logs written with the real LogWriter."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.io import LogWriter, SimulationInfo, channels


def jpeg(value: int, shape: tuple[int, int] = (24, 48)) -> bytes:
    image = np.full((*shape, 3), value % 256, dtype=np.uint8)
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return data.tobytes()


def png(value: int, shape: tuple[int, int] = (24, 48)) -> bytes:
    image = np.full((*shape, 3), value % 256, dtype=np.uint8)
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def write_derived_log(
    path: Path,
    *,
    name: str = "sim-a",
    role: str = "anomalous",
    benchmark: str = "bench",
    n_frames: int = 60,
    fps: float = 20.0,
    off_track: list[tuple[int, int]] = ((40, 50),),
    scores: dict[str, np.ndarray] | None = None,
    stochastic: tuple[str, ...] = ("mcd",),
    attention: str | None = None,
    extra: dict | None = None,
    cte: bool = True,
    speed: np.ndarray | None = None,
    monitor: dict[str, np.ndarray] | None = None,
    recorded_threshold: float | None = None,
) -> Path:
    """A derived log: camera, steering, CTE, off-track runs ``[start, end)``, score channels.

    ``scores`` maps label -> ``(n_frames,)`` scores (default: ``mcd`` ramping 0 -> 1); labels in
    ``stochastic`` also get ``mean``/``variance``/``std``/``n_samples`` fields. ``speed``: an
    ``(n_frames,)`` ``/vehicle/speed`` series (m/s); ``monitor``: flag -> ``(n_frames,)`` bool
    on ``/monitor/<flag>`` and ``recorded_threshold`` in every score message, as the online
    monitor writes them.
    """
    info = SimulationInfo(
        name=name, benchmark=benchmark, role=role, origin="test", fps=fps, extra=dict(extra or {})
    )
    if scores is None:
        scores = {"mcd": np.linspace(0.0, 1.0, n_frames)}
    flags = np.zeros(n_frames, dtype=bool)
    for start, end in off_track:
        flags[start:end] = True
    step = round(1e9 / fps)
    with LogWriter(path, info) as log:
        for i in range(n_frames):
            t = i * step
            log.camera(t, jpeg(i))
            log.scalar(channels.STEERING, t, 0.01 * (i % 10))
            if cte:
                log.scalar(channels.CTE, t, 3.0 if flags[i] else 0.05 * i / n_frames)
            log.flag(channels.OFF_TRACK, t, bool(flags[i]))
            if speed is not None:
                log.scalar(channels.SPEED, t, float(speed[i]))
            for flag, states in (monitor or {}).items():
                log.flag(channels.MONITOR_PREFIX + flag, t, bool(states[i]))
            recorded = {} if recorded_threshold is None else {"threshold": recorded_threshold}
            for label, values in scores.items():
                if label in stochastic:
                    log.score(
                        label,
                        t,
                        values[i],
                        mean=0.02 * (i % 10),
                        variance=values[i],
                        std=float(np.sqrt(values[i])),
                        n_samples=8,
                        **recorded,
                    )
                else:
                    log.score(label, t, values[i], **recorded)
            if attention is not None:
                log.image(channels.attention_topic(attention), t, png(255 - i), fmt="png")
    return path


@pytest.fixture
def write_log():
    """The :func:`write_derived_log` factory (test modules cannot import conftest under
    pytest's importlib mode)."""
    return write_derived_log
