"""What the simulator hands the driver each step, and what a step monitor may ask of the loop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IMAGE_HEIGHT, IMAGE_WIDTH = 160, 320


@dataclass(frozen=True)
class Observation:
    """The state of the world at one frame, as the camera and the track geometry see it.

    Attributes:
        frame: index of the frame in the run (0, 1, ...).
        t_ns: time since the start of the run, in nanoseconds (``frame * 1e9 / fps``).
        image: ``(160, 320, 3)`` RGB uint8 front-camera frame, or ``None`` when the simulator
            runs without rendering (physics-only mode, for drivers that do not look).
        x, y: position of the car in the world, metres (x east, y north).
        yaw: heading of the car, radians, counter-clockwise from +x.
        speed: forward speed, m/s.
        steering: steering command applied during the previous step, in [-1, 1] (positive =
            right), 0 at the first frame; with actuator latency, the command of an earlier frame.
        throttle: throttle command applied during the previous step, in [-1, 1] (negative =
            braking).
        cte: signed cross-track error, metres, positive = right of the centreline (in the
            driving direction).
        heading_error: car heading minus road heading, radians, wrapped to (-pi, pi].
        off_track: whether the car is in a failure (|cte| exceeded the road half-width and it
            has not been put back yet).
        progress: laps driven since the start, along the centreline (1.5 = one lap and a half).
        track_s: arc length of the car's projection on the centreline, metres, in [0, length).
        respawned: whether the car was put back on the centreline during the previous step.
        condition: canonical condition name (``nominal``, ``fog``, ``night+fog``, ...).
        intensity: condition intensity in force at this frame, in [0, 1] (the largest of the
            components of a combination; 0 for nominal).
        intensities: intensity of each component of the condition at this frame.
        lateral_speed: sideways speed of the reference point, m/s, positive = to the right:
            zero while the tyres roll without slip, large in a slide; ``None`` when the
            simulator does not know it.
    """

    frame: int
    t_ns: int
    image: np.ndarray | None
    x: float
    y: float
    yaw: float
    speed: float
    steering: float
    throttle: float
    cte: float
    heading_error: float
    off_track: bool
    progress: float
    track_s: float
    respawned: bool = False
    condition: str = "nominal"
    intensity: float = 0.0
    intensities: tuple[tuple[str, float], ...] = ()
    lateral_speed: float | None = None


@dataclass(frozen=True)
class Command:
    """What a step monitor asks of the loop for the coming step (``None`` fields: no change).

    Attributes:
        target_speed: speed the throttle controller should hold, m/s (0 brakes to a halt).
            When several monitors answer, the lowest target wins.
        steering: steering to apply instead of the driver's, in [-1, 1] (a fallback
            controller's during a handover); the log records it as the steering applied. When
            several monitors answer, the first one's wins.
        end_run: end the run after this frame (a fail-safe that gave up: a car stranded in a
            minimal-risk stop); the result says ``ended_by_monitor``.
    """

    target_speed: float | None = None
    steering: float | None = None
    end_run: bool = False

    def __post_init__(self) -> None:
        if self.target_speed is not None and not (self.target_speed >= 0.0):
            raise ValueError(f"Command.target_speed must be >= 0 m/s, got {self.target_speed}")
        if self.steering is not None and not (-1.0 <= self.steering <= 1.0):
            raise ValueError(f"Command.steering must be in [-1, 1], got {self.steering}")
