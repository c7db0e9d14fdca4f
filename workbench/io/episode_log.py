"""Recording a simulated run into its MCAP log: the recorder the pipeline hands the episode.

The closed loop (:func:`workbench.sim.episode.run_episode`) reports every frame, the condition
and the run's summary to an :class:`~workbench.sim.episode.EpisodeRecorder`; this one encodes
the camera frames as JPEG at a fixed quality (so that a seed gives the same bytes) and writes
the simulation log contract (``docs/sim.md``). Step monitors of the run write their own channels
(scores, alarm flags, a metadata record) through it into the same log.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import cv2

from workbench.errors import OutputError
from workbench.io import channels
from workbench.io.log_writer import LogWriter

if TYPE_CHECKING:
    from workbench.sim.episode import EpisodeResult
    from workbench.sim.observation import Observation


class McapRecorder:
    """An episode recorder writing into an open :class:`LogWriter`.

    Args:
        log: the run's log (the caller opens and closes it).
        jpeg_quality: quality of the camera JPEGs (the spec's, so that logs are reproducible).
    """

    def __init__(self, log: LogWriter, jpeg_quality: int = 90) -> None:
        self.log = log
        self.jpeg_quality = int(jpeg_quality)

    # -- EpisodeRecorder ----------------------------------------------------------------------

    def frame(self, obs: Observation, steering: float, throttle: float) -> None:
        """The camera frame and the signals of one step (throttle < 0 is logged as brake)."""
        log, t = self.log, obs.t_ns
        if obs.image is not None:
            bgr = cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR)
            ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:  # pragma: no cover - OpenCV fails only on invalid input
                raise OutputError(f"{log.path}: frame {obs.frame}: JPEG encoding failed")
            log.camera(t, jpeg.tobytes())
        scalars = {
            channels.STEERING: steering,
            channels.THROTTLE: max(0.0, throttle),
            channels.BRAKE: max(0.0, -throttle),
            channels.SPEED: obs.speed,
            channels.CTE: obs.cte,
        }
        if obs.lateral_speed is not None:
            scalars[channels.LATERAL_SPEED] = obs.lateral_speed
        log.scalars(t, scalars)
        log.flag(channels.OFF_TRACK, t, obs.off_track)

    def condition(self, t_ns: int, name: str, intensity: float) -> None:
        self.log.condition(t_ns, name, intensity)

    def finish(self, result: EpisodeResult) -> None:
        """The run's summary as the ``episode`` metadata record."""
        self.log.metadata(channels.EPISODE_METADATA, result.to_dict())

    # -- channels of the step monitors --------------------------------------------------------

    def score(
        self, label: str, t_ns: int, value: float, **fields: float | int | bool | str
    ) -> None:
        self.log.score(label, t_ns, value, **fields)

    def flag(self, topic: str, t_ns: int, value: bool) -> None:
        self.log.flag(topic, t_ns, value)

    def metadata(self, name: str, record: dict[str, Any]) -> None:
        self.log.metadata(name, record)
