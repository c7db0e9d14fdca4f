"""What the viewer marks on the timeline, computed without rerun: failure onsets, alarms,
detection windows and the text-log events that describe them.

Pure functions over numpy arrays and a polars frame table, so that they are tested by hand and
the recording code in :mod:`workbench.viz.recording` only has to turn them into columns.

Conventions (those of ``PROTOCOL.md``):

- a failure's **onset** is a frame ``f`` with ``off_track[f-1] == 0`` and ``off_track[f] == 1``
  (frame 0 is never an onset: nothing says the car was on track before it);
- an **alarm** is a frame whose score is at or above its threshold
  (:func:`workbench.evaluation.calibration.raises_alarm`); an alarm *starts* at a false->true
  edge of that condition. With the default ``max`` window aggregation a frame is an alarm
  exactly when the one-second window holding it is; with ``mean`` aggregation the windows fire
  later than frames;
- the **detection windows** of a failure are the TTF seconds before its onset in which a
  warning counts as a prediction: ``[onset - ttf_max, onset - ttf_min)`` seconds (1 to 3 s by
  default), clipped at the start of the run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import polars as pl

from workbench.contract import onset_frames, rising_edges
from workbench.defaults import OPERATING_CONFIDENCE
from workbench.errors import ConfigError
from workbench.evaluation.calibration import raises_alarm
from workbench.io import channels
from workbench.io.frame_table import FrameTable

DEFAULT_ROAD_HALF_WIDTH_M = 3.0
"""Road half-width (m) for the CTE limit lines when a log's metadata gives none (the built-in
simulator's default track half-width)."""

HALF_WIDTH_KEYS = (
    "road_half_width_m",
    "road_half_width",
    "half_width_m",
    "half_width",
    "track_half_width",
)
"""Keys of ``SimulationInfo.extra`` that may carry the road half-width in metres (first wins)."""


@dataclass(frozen=True)
class ViewConfig:
    """How a simulation is drawn.

    Attributes:
        confidence: confidence level of the thresholds shown, in (0, 1).
        ttf_min_s: detection windows end this many seconds before an onset.
        ttf_max_s: detection windows start this many seconds before an onset.
        default_half_width_m: road half-width (metres) when the metadata has none.
        attention_opacity: opacity of ThirdEye attention maps drawn over the camera, in [0, 1].
        batch_frames: camera frames sent per ``send_columns`` call (bounds memory, not speed).
    """

    confidence: float = OPERATING_CONFIDENCE
    ttf_min_s: float = 1.0
    ttf_max_s: float = 3.0
    default_half_width_m: float = DEFAULT_ROAD_HALF_WIDTH_M
    attention_opacity: float = 0.5
    batch_frames: int = 256

    def __post_init__(self) -> None:
        if not 0.0 < self.confidence < 1.0:
            raise ConfigError(f"confidence must be in (0, 1), got {self.confidence}")
        if not 0.0 <= self.ttf_min_s < self.ttf_max_s:
            raise ConfigError(
                "detection window: expected 0 <= ttf_min_s < ttf_max_s, "
                f"got {self.ttf_min_s} and {self.ttf_max_s}"
            )
        if not self.default_half_width_m > 0:
            raise ConfigError(
                f"default_half_width_m must be positive, got {self.default_half_width_m}"
            )
        if not 0.0 <= self.attention_opacity <= 1.0:
            raise ConfigError(f"attention_opacity must be in [0, 1], got {self.attention_opacity}")
        if self.batch_frames < 1:
            raise ConfigError(f"batch_frames must be at least 1, got {self.batch_frames}")


@dataclass(frozen=True)
class Threshold:
    """A calibrated threshold of one scorer: the value and where it came from (for the legend)."""

    value: float
    source: str  # e.g. "results/thresholds.parquet" or "fitted on 3 nominal logs"


@dataclass(frozen=True)
class Event:
    """One line of the viewer's text log, at a frame."""

    frame: int
    t_ns: int
    level: str  # rerun TextLog level: "ERROR", "WARN", "INFO"
    text: str


@dataclass(frozen=True)
class Timeline:
    """Everything the viewer marks on one simulation's timeline.

    Attributes:
        onsets: ``(k,)`` frame indexes of failure onsets.
        windows: ``(w, 2)`` frame ranges ``[start, end)`` of the detection windows, one per onset
            whose window is not empty after clipping (in onset order).
        window_onsets: ``(w,)`` the onset each window belongs to.
        alarms: label -> ``(n,)`` bool, frame at or above the scorer's threshold.
        alarm_starts: label -> frame indexes where an alarm starts.
        events: text-log events in frame order (ties: condition changes, onsets, windows, alarms).
    """

    onsets: np.ndarray
    windows: np.ndarray
    window_onsets: np.ndarray
    alarms: dict[str, np.ndarray] = field(default_factory=dict)
    alarm_starts: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)

    def in_window(self, n_frames: int) -> np.ndarray:
        """``(n,)`` bool: frame lies in some detection window."""
        mask = np.zeros(n_frames, dtype=bool)
        for start, end in self.windows:
            mask[start:end] = True
        return mask


def alarm_starts(alarm: np.ndarray) -> np.ndarray:
    """Frames where an alarm starts: frame 0 if it is already above threshold, then every
    false->true edge (unlike an onset, an alarm at the first frame is a real warning)."""
    alarm = np.asarray(alarm, dtype=bool)
    starts = rising_edges(alarm)
    return np.concatenate([[0], starts]) if alarm.size and alarm[0] else starts


def detection_windows(
    t_ns: np.ndarray, onsets: np.ndarray, ttf_min_s: float, ttf_max_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Frame ranges of the detection windows ``[onset - ttf_max, onset - ttf_min)`` seconds.

    Args:
        t_ns: ``(n,)`` strictly increasing frame timestamps (ns).
        onsets: ``(k,)`` onset frame indexes.
        ttf_min_s, ttf_max_s: the window in seconds before each onset.

    Returns:
        ``((w, 2) int64 [start, end) frame ranges, (w,) onset of each)``; windows that are empty
        (onset closer to the start than ``ttf_min_s``) are left out.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    onsets = np.asarray(onsets, dtype=np.int64)
    onset_t = t_ns[onsets]
    starts = np.searchsorted(t_ns, onset_t - round(ttf_max_s * 1e9), side="left")
    ends = np.searchsorted(t_ns, onset_t - round(ttf_min_s * 1e9), side="left")
    keep = ends > starts
    return np.stack([starts[keep], ends[keep]], axis=1).reshape(-1, 2), onsets[keep]


def _seconds(t_ns: int) -> str:
    return f"{t_ns / 1e9:.2f} s"


def build_timeline(
    df: pl.DataFrame, thresholds: dict[str, Threshold], config: ViewConfig
) -> Timeline:
    """Onsets, detection windows, alarms and text events of one simulation.

    Args:
        df: frame table (``frame``, ``t_ns``, ``off_track``, ``score:<label>``, ...).
        thresholds: label -> threshold; scorers without one get no alarms.
        config: windows and confidence.
    """
    t_ns = df[channels.T_NS].to_numpy()
    n = df.height
    off_track = df["off_track"].fill_null(False).to_numpy().astype(bool) if n else np.zeros(0, bool)
    onsets = onset_frames(off_track)
    windows, window_onsets = detection_windows(t_ns, onsets, config.ttf_min_s, config.ttf_max_s)
    onset_number = {int(f): k for k, f in enumerate(onsets, start=1)}
    # (frame, order among the events of a frame, event): condition changes, onsets, windows, alarms
    events: list[tuple[int, int, Event]] = []
    for k, f in enumerate(onsets, start=1):
        text = f"failure #{k}: off track at {_seconds(t_ns[f])} (frame {f})"
        events.append((int(f), 0, Event(int(f), int(t_ns[f]), "ERROR", text)))
    for (start, end), f in zip(windows, window_onsets, strict=True):
        text = (
            f"detection window of failure #{onset_number[int(f)]} opens "
            f"({config.ttf_max_s:g} to {config.ttf_min_s:g} s before its onset, "
            f"frames {start}-{end - 1})"
        )
        events.append((int(start), 1, Event(int(start), int(t_ns[start]), "INFO", text)))
    events.extend(_condition_events(df, t_ns))
    alarms: dict[str, np.ndarray] = {}
    starts_by_label: dict[str, np.ndarray] = {}
    for label, threshold in thresholds.items():
        column = channels.score_column(label)
        if column not in df.columns:
            continue
        scores = df[column].to_numpy().astype(np.float64)
        # A frame without a score (null -> NaN) never raises an alarm.
        above = raises_alarm(np.nan_to_num(scores, nan=-np.inf), threshold.value)
        alarms[label] = above
        starts_by_label[label] = alarm_starts(above)
        events.extend(
            _alarm_events(label, threshold, scores, starts_by_label[label], t_ns, onsets, config)
        )
    events.sort(key=lambda item: (item[0], item[1]))
    return Timeline(
        onsets=onsets,
        windows=windows,
        window_onsets=window_onsets,
        alarms=alarms,
        alarm_starts=starts_by_label,
        events=[e for _f, _o, e in events],
    )


def _condition_events(df: pl.DataFrame, t_ns: np.ndarray) -> list[tuple[int, int, Event]]:
    """An event where the condition changes (a ramp changes the intensity every frame; only a
    change of condition is an event)."""
    n = df.height
    if channels.CONDITION_NAME not in df.columns or df[channels.CONDITION_NAME].null_count() >= n:
        return []
    names = df[channels.CONDITION_NAME].fill_null("")
    if channels.CONDITION_INTENSITY in df.columns:
        intensity_column = df[channels.CONDITION_INTENSITY].cast(pl.Float64).fill_null(np.nan)
        intensity = intensity_column.to_numpy()
    else:
        intensity = np.full(n, np.nan)
    changes = np.flatnonzero(((names != names.shift(1)).fill_null(True) & (names != "")).to_numpy())
    events = []
    for f in changes:
        level = "" if np.isnan(intensity[f]) else f" (intensity {intensity[f]:.2f})"
        text = f"condition {names[int(f)]}{level} from {_seconds(t_ns[f])}"
        events.append((int(f), -1, Event(int(f), int(t_ns[f]), "INFO", text)))
    return events


def _alarm_events(
    label: str,
    threshold: Threshold,
    scores: np.ndarray,
    starts: np.ndarray,
    t_ns: np.ndarray,
    onsets: np.ndarray,
    config: ViewConfig,
) -> list[tuple[int, int, Event]]:
    """An event where each alarm starts, with the time to the failure that follows it."""
    onset_number = {int(f): k for k, f in enumerate(onsets, start=1)}
    events = []
    for f in starts:
        following = onsets[onsets > f]
        lead = ""
        if following.size:
            dt = (t_ns[following[0]] - t_ns[f]) / 1e9
            lead = f"; failure #{onset_number[int(following[0])]} follows in {dt:.2f} s"
        text = (
            f"{label} alarm: score {scores[f]:.4g} >= threshold {threshold.value:.4g} "
            f"(confidence {config.confidence:g}) at {_seconds(t_ns[f])} (frame {f}){lead}"
        )
        events.append((int(f), 2, Event(int(f), int(t_ns[f]), "WARN", text)))
    return events


def road_half_width(extra: dict[str, object], default: float) -> tuple[float, str]:
    """The road half-width in metres and where it came from (a metadata key or ``"default"``)."""
    for key in HALF_WIDTH_KEYS:
        value = extra.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
            return float(value), f"metadata extra.{key}"
    return default, "default"


def mask_changes(mask: np.ndarray, label: str) -> tuple[np.ndarray, list[str]]:
    """Run-length encode a bool mask for rerun's state timeline: ``(frames where it changes,
    new states)``, the state being ``label`` where true and ``""`` (a reset: a gap) elsewhere;
    the leading gap is dropped (nothing to reset yet)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.size == 0:
        return np.zeros(0, np.int64), []
    change = np.flatnonzero(np.diff(mask.astype(np.int8)) != 0) + 1
    frames = np.concatenate([[0], change]) if mask[0] else change
    values = [label if mask[f] else "" for f in frames]
    return frames.astype(np.int64), values


def odometer_m(t_ns: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """``(n,)`` distance driven (m) at each frame from the logged speed, trapezoid rule.

    Two runs of the same spec start at the same place, so distance driven is distance along the
    track until one of them leaves it: the axis on which a slowed fail-safe run and its baseline
    show the same bend at the same point. Frames without a speed sample take the last one before
    (0 before the first).

    Raises:
        ConfigError: no frame has a finite speed.
    """
    t_s = (np.asarray(t_ns, dtype=np.int64) - int(t_ns[0])) / 1e9 if len(t_ns) else np.zeros(0)
    speed = np.asarray(speed_mps, dtype=np.float64)
    if not np.isfinite(speed).any():
        raise ConfigError("no /vehicle/speed sample: distance along the track is unknown")
    known = np.isfinite(speed)
    last = np.maximum.accumulate(np.where(known, np.arange(len(speed)), -1))
    filled = np.where(last >= 0, speed[np.maximum(last, 0)], 0.0)
    filled = np.abs(filled)
    steps = np.diff(t_s) * (filled[1:] + filled[:-1]) / 2.0
    return np.concatenate([[0.0], np.cumsum(steps)])


def recorded_thresholds(table: FrameTable) -> dict[str, Threshold]:
    """The thresholds the online monitor of a monitored run recorded with its scores
    (``score:<label>:threshold``), at the monitor's own confidence."""
    result = {}
    for label in table.score_labels:
        column = channels.score_column(label, "threshold")
        if column in table.df.columns:
            values = table.df[column].drop_nulls()
            if values.len():
                result[label] = Threshold(float(values[-1]), "recorded by the online monitor")
    return result
