"""Onsets, alarms, detection windows and events: hand-computable cases and invariants."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError
from workbench.viz.timeline import (
    DEFAULT_ROAD_HALF_WIDTH_M,
    Threshold,
    ViewConfig,
    alarm_starts,
    build_timeline,
    detection_windows,
    mask_changes,
    onset_frames,
    road_half_width,
)

FPS = 10
STEP = 100_000_000  # 10 Hz


def test_onsets_are_false_to_true_edges_and_frame_zero_is_never_one() -> None:
    assert onset_frames(np.array([0, 1, 1, 0, 1], bool)).tolist() == [1, 4]
    assert onset_frames(np.array([1, 1, 0, 0], bool)).tolist() == []
    assert onset_frames(np.zeros(0, bool)).tolist() == []


def test_an_alarm_can_start_at_frame_zero() -> None:
    assert alarm_starts(np.array([1, 1, 0, 1], bool)).tolist() == [0, 3]
    assert alarm_starts(np.array([0, 0, 1], bool)).tolist() == [2]


def test_detection_windows_are_one_to_three_seconds_before_the_onset() -> None:
    t = np.arange(100) * STEP
    windows, owners = detection_windows(t, np.array([50, 15, 5]), 1.0, 3.0)
    # onset 50 (5.0 s): [2.0 s, 4.0 s) = frames 20..39; onset 15 (1.5 s): clipped to [0, 0.5 s);
    # onset 5 (0.5 s): its window would end before the run starts, so it has none.
    assert windows.tolist() == [[20, 40], [0, 5]]
    assert owners.tolist() == [50, 15]


def test_mask_changes_run_length_encode_with_gaps() -> None:
    frames, states = mask_changes(np.array([0, 1, 1, 0, 0, 1], bool), "x")
    assert frames.tolist() == [1, 3, 5]
    assert states == ["x", "", "x"]
    frames, states = mask_changes(np.array([1, 1, 0], bool), "x")
    assert frames.tolist() == [0, 2] and states == ["x", ""]


def _table(off: list[int], scores: list[float]) -> pl.DataFrame:
    n = len(off)
    return pl.DataFrame(
        {
            "frame": np.arange(n),
            "t_ns": np.arange(n) * STEP,
            "off_track": pl.Series([bool(x) for x in off], dtype=pl.Boolean),
            "score:a": np.asarray(scores, dtype=float),
        }
    )


def test_timeline_events_name_onsets_windows_and_alarms_in_order() -> None:
    off = [0] * 40 + [1] * 5 + [0] * 5
    scores = [0.1] * 20 + [0.9] * 3 + [0.1] * 27
    timeline = build_timeline(_table(off, scores), {"a": Threshold(0.5, "test")}, ViewConfig())
    assert timeline.onsets.tolist() == [40]
    assert timeline.windows.tolist() == [[10, 30]]
    assert timeline.alarm_starts["a"].tolist() == [20]
    assert timeline.alarms["a"].sum() == 3
    assert [(e.frame, e.level) for e in timeline.events] == [
        (10, "INFO"),
        (20, "WARN"),
        (40, "ERROR"),
    ]
    assert "failure #1 follows in 2.00 s" in timeline.events[1].text
    assert timeline.in_window(50).sum() == 20


def test_a_score_equal_to_the_threshold_is_an_alarm_and_nan_never_is() -> None:
    timeline = build_timeline(
        _table([0, 0, 0], [0.5, np.nan, 0.4]), {"a": Threshold(0.5, "t")}, ViewConfig()
    )
    assert timeline.alarms["a"].tolist() == [True, False, False]


def test_scorers_without_threshold_get_no_alarms() -> None:
    timeline = build_timeline(_table([0, 1], [9.0, 9.0]), {}, ViewConfig())
    assert timeline.alarms == {} and [e.level for e in timeline.events] == ["ERROR"]


def test_half_width_from_metadata_or_default() -> None:
    assert road_half_width({"road_half_width_m": 4.5}, 3.0) == (
        4.5,
        "metadata extra.road_half_width_m",
    )
    assert road_half_width({"half_width": 2}, 3.0) == (2.0, "metadata extra.half_width")
    assert road_half_width({"half_width": True}, 3.0) == (3.0, "default")
    assert road_half_width({}, DEFAULT_ROAD_HALF_WIDTH_M) == (DEFAULT_ROAD_HALF_WIDTH_M, "default")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"confidence": 1.0},
        {"confidence": 0.0},
        {"ttf_min_s": 3.0, "ttf_max_s": 1.0},
        {"default_half_width_m": 0},
        {"attention_opacity": 2},
        {"batch_frames": 0},
    ],
)
def test_view_config_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        ViewConfig(**kwargs)


@settings(max_examples=60, deadline=None)
@given(
    off=st.lists(st.booleans(), min_size=1, max_size=120),
    ttf=st.tuples(st.floats(0.0, 2.0), st.floats(0.1, 3.0)).map(lambda p: (p[0], p[0] + p[1])),
)
def test_windows_lie_before_their_onset_within_the_ttf_range(
    off: list[bool], ttf: tuple[float, float]
) -> None:
    t = np.arange(len(off)) * STEP
    onsets = onset_frames(np.array(off, bool))
    windows, owners = detection_windows(t, onsets, *ttf)
    assert len(windows) <= len(onsets)
    for (start, end), onset in zip(windows, owners, strict=True):
        assert 0 <= start < end <= onset
        lead_s = (t[onset] - t[start:end]) / 1e9
        assert (lead_s <= ttf[1] + 1e-9).all() and (lead_s > ttf[0] - 1e-9).all()


def test_condition_changes_are_events() -> None:
    df = _table([0, 0, 0, 0], [0.0] * 4).with_columns(
        pl.Series("condition", ["fog", "fog", "rain", None]),
        pl.Series("condition_intensity", [0.4, 0.5, 1.0, None]),
    )
    events = build_timeline(df, {}, ViewConfig()).events
    assert [(e.frame, e.text) for e in events] == [
        (0, "condition fog (intensity 0.40) from 0.00 s"),
        (2, "condition rain (intensity 1.00) from 0.20 s"),
    ]
