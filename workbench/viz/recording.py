"""One simulation as a rerun recording, logged column by column, and the blueprint that lays it out.

Only this module and :mod:`workbench.viz.styles` (the series' static appearance) import rerun,
at call time: importing it costs about a second, and nothing else in the workbench should pay
for it. Every series is sent with
``RecordingStream.send_columns`` on two timelines, ``time`` (duration since the start of the run,
from the log's nanosecond timestamps) and ``frame`` (the camera frame index); nothing is logged
frame by frame from Python.

Entity paths (relative to the recording root):

===============================  =========================================================
``camera/image``                 the front-camera JPEG as recorded (``EncodedImage``, no re-encode)
``camera/attention/<label>``     ThirdEye attention maps, drawn over the image (opacity, draw order)
``scores/<label>/score``         the ``/uncertainty/<label>`` series (higher = more uncertain)
``scores/<label>/threshold``     its threshold at the chosen confidence: a horizontal line
``scores/<label>/alarms``        frames above the threshold (markers)
``scores/<label>/failures``      the score at each failure onset (markers)
``driving/steering/applied``     steering command applied, in [-1, 1]
``driving/steering/<label>``     mean predicted steering of a stochastic scorer
``driving/cte/cte``              signed cross-track error (m, positive = right of centre)
``driving/cte/left_edge``,       the road edges at -/+ half-width (horizontal lines)
``driving/cte/right_edge``
``driving/cte/off_track``        CTE at off-track frames (markers)
``driving/cte/lateral_speed``    sideways speed (m/s, positive = right) when the log has it: a
                                 slide shows as a growing lateral speed before the car leaves
``timeline/off_track``           off-track band (``StateChange`` lane)
``timeline/detection_window``    the 1-3 s before each onset (``StateChange`` lane)
``timeline/alarm/<label>``       when each scorer is above its threshold (``StateChange`` lane)
``events``                       onsets, window openings and alarms (``TextLog``)
``info``                         simulation metadata, thresholds and their sources (static)
===============================  =========================================================
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.io import channels
from workbench.io.frame_table import FrameTable
from workbench.viz.sink import TIME, SimulationSink
from workbench.viz.styles import (
    ALARM_STATE,
    BLUE,
    OFF_TRACK_STATE,
    ORANGE,
    log_info_document,
    log_series_styles,
    window_state,
)
from workbench.viz.timeline import (
    Threshold,
    Timeline,
    ViewConfig,
    build_timeline,
    mask_changes,
    road_half_width,
)

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

APPLICATION_ID = "misbehaviour-workbench"
# Rows (top, bottom) of a 160-row camera frame that the DAVE-2 input leaves out (sky, hood): the
# crop of workbench.models.preprocessing, repeated here because viz must not import torch
# (tests/viz check that the two agree).
DAVE2_CROP_OF_160 = (60, 25)


@dataclass
class ImageStream:
    """Encoded images of one channel in log order: ``t_ns`` and the bytes (JPEG or PNG).

    ``batches`` yields ``(t_ns (B,) int64, data list[bytes])`` so that a long log never has to
    sit in memory at once.
    """

    batches: Iterable[tuple[np.ndarray, list[bytes]]]


@dataclass
class SimulationView:
    """What is drawn for one simulation.

    Attributes:
        table: its frame table (derived logs carry ``score:<label>`` columns).
        camera: the front-camera frames.
        attention: label -> attention-map images (ThirdEye), possibly empty.
        thresholds: label -> threshold at ``config.confidence``; scorers without one get no line.
        monitor_states: what the online monitor of a monitored run recorded
            (``/monitor/alarm``, ``/monitor/failsafe``): state name -> ``(n,)`` bool per frame
            (see :data:`MONITOR_STATES`); empty for logs without a monitor.
    """

    table: FrameTable
    camera: ImageStream
    attention: dict[str, ImageStream] = field(default_factory=dict)
    thresholds: dict[str, Threshold] = field(default_factory=dict)
    monitor_states: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class LoggedSummary:
    """What was logged for one simulation (for the CLI summary and the tests)."""

    name: str
    frames: int
    images: int
    attention_images: dict[str, int]
    onsets: int
    alarm_starts: dict[str, int]
    half_width_m: float
    half_width_source: str


def recording_id(simulation_name: str) -> str:
    """A stable recording id per simulation, so viewing a log twice replaces its recording."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"misbehaviour-workbench/{simulation_name}"))


def new_stream(simulation_name: str) -> rr.RecordingStream:
    """A recording stream of its own (not the global one) for one simulation."""
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(simulation_name))
    rec.send_recording_name(simulation_name)
    return rec


def media_type(data: bytes) -> str:
    """``image/png`` or ``image/jpeg`` from the magic bytes (attention maps may be either)."""
    return "image/png" if data[:8] == b"\x89PNG\r\n\x1a\n" else "image/jpeg"


def _send_scalars(
    rec: SimulationSink, path: str, t_ns: np.ndarray, frames: np.ndarray, values: np.ndarray
) -> int:
    """Send a scalar series; frames whose value is NaN (null in the table) are left out."""
    import rerun as rr

    values = np.asarray(values, dtype=np.float64)
    keep = np.isfinite(values)
    if not keep.any():
        return 0
    rec.send_columns(
        path,
        indexes=rec.index(t_ns[keep], frames[keep]),
        columns=rr.Scalars.columns(scalars=values[keep]),
        strict=True,
    )
    return int(keep.sum())


def _send_hline(rec: SimulationSink, path: str, t_ns: np.ndarray, value: float) -> None:
    """A horizontal line across the run: the same value at the first and the last frame."""
    ends = np.array([0, len(t_ns) - 1])
    _send_scalars(rec, path, t_ns[ends], ends, np.full(2, value))


def _send_states(
    rec: SimulationSink, path: str, t_ns: np.ndarray, frames: np.ndarray, values: list[str]
) -> None:
    import rerun as rr

    if len(frames):
        rec.send_columns(
            path,
            indexes=rec.index(t_ns[frames], frames),
            columns=rr.StateChange.columns(state=values),
            strict=True,
        )


def _column(df: pl.DataFrame, name: str) -> np.ndarray:
    return (
        df[name].cast(pl.Float64).to_numpy() if name in df.columns else np.full(df.height, np.nan)
    )


def _image_shape(data: bytes) -> tuple[int, int]:
    """(height, width) of an encoded image (decoded once, for geometry only)."""
    from workbench.io import decode_jpeg

    height, width = decode_jpeg(data, "image").shape[:2]
    return int(height), int(width)


def _send_images(
    rec: SimulationSink,
    path: str,
    stream: ImageStream,
    frame_t_ns: np.ndarray,
    on_first: Any = None,
) -> tuple[int, tuple[int, int] | None]:
    """Send encoded images as they are; each gets the index of the camera frame at or before it.

    Returns the number of images and the (height, width) of the first; ``on_first(shape)`` is
    called with it before anything is sent (to log the entity's placement first).
    """
    import rerun as rr

    count = 0
    shape = None
    for t_ns, data in stream.batches:
        if not data:
            continue
        if shape is None:
            shape = _image_shape(data[0])
            if on_first is not None:
                on_first(shape)
        frames = np.maximum(np.searchsorted(frame_t_ns, t_ns, side="right") - 1, 0)
        rec.send_columns(
            path,
            indexes=rec.index(t_ns, frames),
            columns=rr.EncodedImage.columns(blob=data, media_type=[media_type(d) for d in data]),
            strict=True,
        )
        count += len(data)
    return count, shape


def attention_placement(
    camera_hw: tuple[int, int], map_hw: tuple[int, int]
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Where an attention map lies on the camera frame: ``((tx, ty), (sx, sy))`` in pixels.

    ThirdEye maps are computed on the DAVE-2 input, the frame with the sky and the hood cropped
    (:data:`DAVE2_CROP_OF_160` rows of a 160-row frame, proportionally for other sizes) and
    resized; the map is scaled back onto the rows it came from. A map of the camera's own size
    lies on the whole frame.
    """
    height, width = camera_hw
    map_h, map_w = map_hw
    if (map_h, map_w) == (height, width):
        return (0.0, 0.0), (1.0, 1.0)
    top = round(height * DAVE2_CROP_OF_160[0] / 160)
    bottom = height - round(height * DAVE2_CROP_OF_160[1] / 160)
    return (0.0, float(top)), (width / map_w, (bottom - top) / map_h)


def log_simulation(
    rec: rr.RecordingStream | SimulationSink, view: SimulationView, config: ViewConfig
) -> LoggedSummary:
    """Log one simulation into ``rec`` (columnar); returns what was logged.

    Args:
        rec: the simulation's own recording stream, already connected to a sink, or a
            :class:`SimulationSink` over one (an entity root and the distance timeline: one side
            of a pair).
        view: frame table, camera frames, attention maps, thresholds and monitor states.
        config: confidence, detection windows, road half-width default, attention opacity.
    """
    if not isinstance(rec, SimulationSink):
        rec = SimulationSink(rec)
    df = view.table.df
    info = view.table.simulation
    n = df.height
    t_ns = df[channels.T_NS].to_numpy().astype(np.int64)
    frames = np.arange(n, dtype=np.int64)
    timeline = build_timeline(df, view.thresholds, config)
    half_width, half_width_source = road_half_width(info.extra, config.default_half_width_m)

    log_series_styles(
        rec, view, config, half_width, half_width_source, legend=rec.legend, tint=rec.tint
    )
    log_info_document(rec, view, config, timeline, half_width, half_width_source)
    images, camera_hw = _send_images(rec, "camera/image", view.camera, t_ns)
    attention_counts = _log_attention(rec, view, t_ns, camera_hw)
    if n == 0:
        return LoggedSummary(
            info.name, 0, images, attention_counts, 0, {}, half_width, half_width_source
        )
    off_track = df["off_track"].fill_null(False).to_numpy().astype(bool)
    _log_driving(rec, view.table, t_ns, frames, off_track, half_width)
    _log_scores(rec, view, timeline, t_ns, frames)
    _log_bands(rec, timeline, config, t_ns, off_track)
    _log_monitor_states(rec, view.monitor_states, t_ns)
    _log_events(rec, timeline)
    return LoggedSummary(
        name=info.name,
        frames=n,
        images=images,
        attention_images=attention_counts,
        onsets=int(timeline.onsets.size),
        alarm_starts={label: int(s.size) for label, s in timeline.alarm_starts.items()},
        half_width_m=half_width,
        half_width_source=half_width_source,
    )


def _log_attention(
    rec: SimulationSink,
    view: SimulationView,
    t_ns: np.ndarray,
    camera_hw: tuple[int, int] | None,
) -> dict[str, int]:
    """Attention maps, each channel placed on the camera rows it was computed from; returns the
    number of images per label."""
    import rerun as rr

    counts = {}
    for label, stream in view.attention.items():

        def place(map_hw: tuple[int, int], label: str = label) -> None:
            if camera_hw is None:
                return
            translation, scale = attention_placement(camera_hw, map_hw)
            rec.log(
                f"camera/attention/{label}",
                rr.Transform3D(translation=[*translation, 0.0], scale=[*scale, 1.0]),
                static=True,
            )

        path = f"camera/attention/{label}"
        counts[label], _shape = _send_images(rec, path, stream, t_ns, place)
    return counts


def _log_driving(
    rec: SimulationSink,
    table: FrameTable,
    t_ns: np.ndarray,
    frames: np.ndarray,
    off_track: np.ndarray,
    half_width: float,
) -> None:
    """Steering (applied and predicted) and CTE with the road edges and off-track marks."""
    df = table.df
    _send_scalars(rec, "driving/steering/applied", t_ns, frames, _column(df, "steering"))
    for label in table.score_labels:
        mean = channels.score_column(label, "mean")
        if mean in df.columns:
            _send_scalars(rec, f"driving/steering/{label}", t_ns, frames, _column(df, mean))
    cte = _column(df, "cte")
    if np.isfinite(cte).any():
        _send_scalars(rec, "driving/cte/cte", t_ns, frames, cte)
        _send_hline(rec, "driving/cte/left_edge", t_ns, -half_width)
        _send_hline(rec, "driving/cte/right_edge", t_ns, half_width)
    if off_track.any():
        marks = np.where(off_track, np.nan_to_num(cte, nan=0.0), np.nan)
        _send_scalars(rec, "driving/cte/off_track", t_ns, frames, marks)
    lateral = _column(df, channels.LATERAL_SPEED_COLUMN)
    if np.isfinite(lateral).any():
        _send_scalars(rec, "driving/cte/lateral_speed", t_ns, frames, lateral)


def _log_scores(
    rec: SimulationSink,
    view: SimulationView,
    timeline: Timeline,
    t_ns: np.ndarray,
    frames: np.ndarray,
) -> None:
    """Per scorer: the score, its threshold, alarms (markers and state lane) and failures."""
    df = view.table.df
    for label in view.table.score_labels:
        score = _column(df, channels.score_column(label))
        _send_scalars(rec, f"scores/{label}/score", t_ns, frames, score)
        threshold = view.thresholds.get(label)
        if threshold is not None:
            _send_hline(rec, f"scores/{label}/threshold", t_ns, threshold.value)
            alarm = timeline.alarms[label]
            alarms = np.where(alarm, score, np.nan)
            _send_scalars(rec, f"scores/{label}/alarms", t_ns, frames, alarms)
            alarm_frames, alarm_states = mask_changes(alarm, ALARM_STATE)
            _send_states(rec, f"timeline/alarm/{label}", t_ns, alarm_frames, alarm_states)
        if timeline.onsets.size:
            marks = np.full(df.height, np.nan)
            marks[timeline.onsets] = np.nan_to_num(score[timeline.onsets], nan=0.0)
            _send_scalars(rec, f"scores/{label}/failures", t_ns, frames, marks)


def _log_bands(
    rec: SimulationSink,
    timeline: Timeline,
    config: ViewConfig,
    t_ns: np.ndarray,
    off_track: np.ndarray,
) -> None:
    """The off-track and detection-window lanes of the state timeline."""
    off_frames, off_states = mask_changes(off_track, OFF_TRACK_STATE)
    _send_states(rec, "timeline/off_track", t_ns, off_frames, off_states)
    window_frames, window_states = mask_changes(timeline.in_window(len(t_ns)), window_state(config))
    _send_states(rec, "timeline/detection_window", t_ns, window_frames, window_states)


MONITOR_STATES = {"alarm": ("monitor alarm", ORANGE), "failsafe": ("fail-safe engaged", BLUE)}
"""State lanes of a monitored run (``timeline/monitor/<state>``): legend and colour."""


def _log_monitor_states(
    rec: SimulationSink, states: dict[str, np.ndarray], t_ns: np.ndarray
) -> None:
    """One lane per state the online monitor recorded: when its alarm was on and when the
    fail-safe was engaged."""
    import rerun as rr

    for state, mask in states.items():
        label, colour = MONITOR_STATES.get(state, (state, ORANGE))
        path = f"timeline/monitor/{state}"
        rec.log(path, rr.StateConfiguration(values=[label], colors=[colour]), static=True)
        frames, values = mask_changes(mask, label)
        _send_states(rec, path, t_ns, frames, values)


def _log_events(rec: SimulationSink, timeline: Timeline) -> None:
    """Onsets, window openings and alarms as a text log."""
    import rerun as rr

    if not timeline.events:
        return
    event_frames = np.array([e.frame for e in timeline.events], dtype=np.int64)
    event_t_ns = np.array([e.t_ns for e in timeline.events], dtype=np.int64)
    rec.send_columns(
        "events",
        indexes=rec.index(event_t_ns, event_frames),
        columns=rr.TextLog.columns(
            text=[e.text for e in timeline.events], level=[e.level for e in timeline.events]
        ),
        strict=True,
    )


def build_blueprint(labels: list[str], attention_labels: list[str] | None = None) -> rrb.Blueprint:
    """The default layout: camera (with attention overlay), event log and metadata on the left;
    stacked time series (one per scorer, then steering, CTE) and the state bands on the right.

    Built from the scorer labels only, so it is independent of the data and the same for every
    simulation viewed together.
    """
    import rerun.blueprint as rrb

    # Legends in the top-left corner cover the start of the run, the least interesting part.
    legend = rrb.PlotLegend(corner=rrb.Corner2D.LeftTop)
    score_views = [
        rrb.TimeSeriesView(
            origin=f"/scores/{label}", name=f"{label}: score and threshold", plot_legend=legend
        )
        for label in labels
    ]
    camera_name = "camera" + (" + attention" if attention_labels else "")
    left = rrb.Vertical(
        rrb.Spatial2DView(origin="/camera", name=camera_name),
        rrb.Tabs(
            rrb.TextLogView(origin="/events", name="events"),
            rrb.TextDocumentView(origin="/info", name="simulation"),
        ),
        row_shares=[1, 1],
    )
    right = rrb.Vertical(
        *score_views,
        rrb.TimeSeriesView(origin="/driving/steering", name="steering", plot_legend=legend),
        rrb.TimeSeriesView(
            origin="/driving/cte", name="cross-track error · lateral speed", plot_legend=legend
        ),
        rrb.StateTimelineView(origin="/timeline", name="off track · detection windows · alarms"),
        # The state view needs room for one lane per alarm plus off-track and windows.
        row_shares=[2] * len(score_views) + [2, 2, 3],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[2, 3]),
        # Collapsed: the time slider stays, the stream tree (a click away) leaves room for plots.
        rrb.TimePanel(timeline=TIME, state="collapsed"),
        rrb.SelectionPanel(expanded=False),
        rrb.BlueprintPanel(expanded=False),
        collapse_panels=False,
    )
