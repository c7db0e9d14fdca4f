"""Faults of the road, of the camera's mounting and of the control loop's timing.

Each is one :class:`~workbench.sim.weather.WeatherEffect` registered by name, with an intensity
in [0, 1] on a stated scale (sources in ``docs/sim.md``):

- road, in the rendered world (stage 0, ``surface``, and stage 2, ``light``): ``faded_markings``
  (up to 90 % of the paint worn away, in pieces fixed to the road), ``low_contrast`` (the
  markings' contrast against the pavement down to a tenth), ``shadow`` (roadside trees' shadows
  on the road, fixed to the world, so they sweep through the frame as the car drives);
- mounting, the camera model (read by the simulator through
  :func:`~workbench.sim.weather.camera_mount`): ``camera_shift`` (the camera up to 1 m right of
  the car's axis), ``camera_tilt`` (up to 4 degrees of pitch up and 6 of roll);
- timing, the control loop (:func:`~workbench.sim.weather.frame_drop_share`,
  :func:`~workbench.sim.weather.extra_latency_s`): ``frame_drop`` (up to 75 % of the frames
  repeat the previous one), ``latency`` (up to 300 ms more between a frame and its actuation).
"""

from __future__ import annotations

import numpy as np

from workbench.sim.camera import ASPHALT
from workbench.sim.weather import WeatherEffect, WeatherFrame, register_effect

BARE_ASPHALT = np.array(ASPHALT, np.float32)
BLEACHED = np.array([40.0, 40.0, 36.0], np.float32)  # how much paler sun-bleached asphalt is


class FadedMarkings(WeatherEffect):
    """Worn paint: pieces of the lines (about 1.5 m long) and flakes of 10 cm are gone, showing
    the asphalt, and what is gone no longer reflects the headlights. The wear is fixed to the
    road, so the same gaps come past every lap. Intensity: share of the paint worn away, 90 %
    at 1."""

    name = "faded_markings"
    needs_detail = True
    worn_at_full = 0.9

    def surface(self, frame: WeatherFrame, intensity: float) -> None:
        assert frame.detail is not None  # needs_detail: apply_weather checks
        # paint survives where the wear field is above the worn share (soft over 0.05)
        kept = np.clip((frame.detail[0] - self.worn_at_full * intensity) * 20.0 + 0.5, 0.0, 1.0)
        frame.blend(BARE_ASPHALT, frame.marking * (1.0 - kept))
        frame.marking = frame.marking * kept


class LowContrast(WeatherEffect):
    """Markings that hardly stand out from the pavement (grey-washed paint on sun-bleached
    asphalt): the pavement lightens by 40 grey levels and each marking's difference from it
    shrinks. Intensity: the markings' contrast against the pavement falls to 1 - 0.9 i of its
    own (a tenth at 1)."""

    name = "low_contrast"

    def surface(self, frame: WeatherFrame, intensity: float) -> None:
        rgb, road = frame.rgb, frame.road
        pavement = BARE_ASPHALT + BLEACHED * intensity
        difference = rgb - BARE_ASPHALT[:, None, None]
        keep = 1.0 - frame.marking * (0.9 * intensity)
        target = pavement[:, None, None] + difference * keep
        rgb += (target - rgb) * road


class Shadow(WeatherEffect):
    """Shadows of roadside trees across the road, fixed in the world (they sweep through the
    frame as the car drives under them): in shadow only the sky's light is left. Intensity:
    depth of the shadow, the light in it falls to 1 - 0.75 i of the sunlit (a quarter at 1, a
    clear day); the sun casts no shadow at night, so they fade with the night's ambient."""

    name = "shadow"
    needs_detail = True
    depth_at_full = 0.75

    def light(self, frame: WeatherFrame, intensity: float) -> None:
        assert frame.detail is not None
        depth = self.depth_at_full * intensity * frame.ambient
        frame.rgb *= 1.0 - depth * frame.detail[1]


class CameraShift(WeatherEffect):
    """The camera mounted off the car's axis (moved to the passenger side), while the driver
    was trained on, and the lane keeper calibrated for, a centred one. Intensity: the lateral
    offset, 1 m to the right at 1 (about a side mirror's position on a compact car)."""

    name = "camera_shift"
    mount_at_full = (1.0, 0.0, 0.0)


class CameraTilt(WeatherEffect):
    """A knocked camera mount: the camera pitched up and rolled, so the horizon sits lower and
    slants and every ground point lands on another pixel. Intensity: 4 degrees of pitch up and
    6 of roll at 1."""

    name = "camera_tilt"
    mount_at_full = (0.0, 4.0, 6.0)


class FrameDrop(WeatherEffect):
    """Frames lost on the camera link: the driver is handed the previous frame again (the
    state of the car goes on; only what the camera shows is stale). Each frame is dropped on
    its own draw from the run's seed. Intensity: share of frames dropped, 75 % at 1 (5 new
    frames a second at 20 Hz)."""

    name = "frame_drop"
    drop_at_full = 0.75


class Latency(WeatherEffect):
    """A slower pipeline between the camera and the steering actuator (inference, a congested
    bus): each command reaches the car later than the frame it was computed from, on top of the
    simulator's one frame period. Intensity: 300 ms of extra delay at 1, applied at the
    physics' 5 ms step (not rounded to frames)."""

    name = "latency"
    latency_at_full_s = 0.3


for _fault in (
    FadedMarkings(),
    LowContrast(),
    Shadow(),
    CameraShift(),
    CameraTilt(),
    FrameDrop(),
    Latency(),
):
    register_effect(_fault)
