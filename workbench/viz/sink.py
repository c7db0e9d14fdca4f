"""Where one simulation's series go: a rerun stream, an entity root and the timelines.

Kept apart from :mod:`workbench.viz.recording` (what is logged) so that a run can be logged
under a root of its own (one side of ``view --pair``) by the same code as a single run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

TIME = "time"
FRAME = "frame"
DISTANCE = "distance_cm"  # view --pair: distance driven, centimetres


class SimulationSink:
    """Where one simulation is logged: a recording stream, the entity root of its paths and the
    timelines of its series.

    Every series goes on ``time`` (duration since the start of the run) and ``frame``; with
    ``distance_m`` also on ``distance_cm`` (distance driven in whole centimetres: rerun sequences
    are integers), the axis on which the two runs of ``view --pair`` line up. With a ``root``
    every entity path starts there (one side of a pair), so one run's series never mix with the
    other's; ``legend`` and ``tint`` tell its series apart on a shared plot. Only what this
    module and :mod:`workbench.viz.styles` call is forwarded.
    """

    def __init__(
        self,
        rec: Any,
        root: str = "",
        distance_m: np.ndarray | None = None,
        *,
        legend: str = "",
        tint: float = 0.0,
    ) -> None:
        self.rec = rec
        self.root = root.strip("/")
        self.distance_m = distance_m
        self.legend = legend  # starts every series name (styles.log_series_styles)
        self.tint = tint  # blends every series colour towards white

    def path(self, path: str) -> str:
        """``path`` under this sink's root."""
        return f"{self.root}/{path.lstrip('/')}" if self.root else path

    def log(self, path: str, *args: Any, **kwargs: Any) -> Any:
        return self.rec.log(self.path(path), *args, **kwargs)

    def send_columns(self, path: str, *args: Any, **kwargs: Any) -> Any:
        return self.rec.send_columns(self.path(path), *args, **kwargs)

    def index(self, t_ns: np.ndarray, frames: np.ndarray) -> list[Any]:
        """Index columns for samples at ``t_ns`` that belong to camera frames ``frames``."""
        import rerun as rr

        frames = np.asarray(frames, dtype=np.int64)
        columns = [
            rr.TimeColumn(
                TIME, duration=np.asarray(t_ns, dtype=np.int64).astype("timedelta64[ns]")
            ),
            rr.TimeColumn(FRAME, sequence=frames),
        ]
        if self.distance_m is not None:
            centimetres = np.round(np.asarray(self.distance_m)[frames] * 100.0).astype(np.int64)
            columns.append(rr.TimeColumn(DISTANCE, sequence=centimetres))
        return columns
