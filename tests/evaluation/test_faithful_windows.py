"""The faithful protocol's own rules by hand: smoothed nominal windows of the replication
package, its frame rate and its configuration checks (PROTOCOL.md, "icst2024")."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.errors import CalibrationError, ConfigError
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.protocols.icst2024 import faithful_nominal_windows

S = 1_000_000_000  # ns per second


def _nominal(name: str, scores, fps: float, off: tuple[int, ...] = ()) -> pl.DataFrame:
    frames = make_frames(name, scores=scores, role="nominal", fps=fps).with_row_index("pos")
    flags = frames["off_track"].to_numpy().copy()
    flags[list(off)] = True
    return frames.with_columns(pl.col("pos").cast(pl.Int64), pl.Series("off_track", flags))


def _windows(aggregation: str = "max") -> dict[str, pl.DataFrame]:
    """``a``: 30 frames at 10 fps, 10 at frame 0 and 0 after it, off track at frame 9;
    ``b``: 10 frames at 10 fps (one window, at the last frame); ``c``: 4 frames at 1 fps;
    ``d``: 2 frames at 2 fps."""
    parts = [
        _nominal("a", [10.0] + [0.0] * 29, 10, off=(9,)),
        _nominal("b", np.arange(1.0, 11.0), 10),
        _nominal("c", [4.0, 3.0, 2.0, 1.0], 1),
        _nominal("d", [5.0, 1.0], 2),
    ]
    sims = pl.DataFrame({"simulation": ["a", "b", "c", "d"], "fps": [10.0, 10.0, 1.0, 2.0]})
    out = faithful_nominal_windows(pl.concat(parts), sims, ["s"], ["a", "b", "c", "d"], aggregation)
    return {name: out.filter(pl.col("simulation") == name) for name in "abcd"}


def test_faithful_nominal_windows_by_hand():
    w = _windows()
    # a: rolling mean over 10 frames from the first (sma = 10, 5, 10/3, ..., 1, then 0); at
    # frames 10 and 20 and the last one (29), the max of the ten smoothed values before it
    a = w["a"]
    assert a["window"].to_list() == [0, 1, 2]
    assert a["value"].to_list() == pytest.approx([10.0, 0.0, 0.0])
    assert a["first_frame"].to_list() == [0, 10, 19]
    assert a["last_frame"].to_list() == [9, 19, 28]
    assert a["start_ns"].to_list() == [0, S, 19 * S // 10]
    assert a["end_ns"].to_list() == [9 * S // 10, 19 * S // 10, 28 * S // 10]
    assert a["off_track"].to_list() == [True, False, False]  # frame 9 is in the first
    assert a["scorer"].to_list() == ["s"] * 3
    assert a["n_frames"].dtype == pl.Int64 and a["n_frames"].null_count() == 3
    # b: 10 frames, a multiple of fps: one window at the last frame, over sma[0..8] (i/2 + 1)
    b = w["b"].row(0, named=True)
    assert (w["b"].height, b["value"], b["first_frame"], b["start_ns"]) == (1, 5.0, 0, 0)
    assert (b["last_frame"], b["end_ns"]) == (8, 8 * S // 10)
    # c at 1 fps: a window at every frame after the first, each the frame before it
    assert w["c"]["value"].to_list() == [4.0, 3.0, 2.0]
    # d, 2 frames at 2 fps: one window at the last frame, of the first frame alone
    assert w["d"]["value"].to_list() == [5.0]


def test_faithful_nominal_windows_with_the_mean():
    w = _windows("mean")
    # a: the mean of sma[0..9] = 10 * (1 + 1/2 + ... + 1/10) / 10
    harmonic = sum(1 / k for k in range(1, 11))
    assert w["a"]["value"].to_list() == pytest.approx([harmonic, 0.0, 0.0])
    # b: the mean of sma[0..8] = mean(1, 1.5, ..., 5)
    assert w["b"]["value"].to_list() == pytest.approx([3.0])
    assert w["d"]["value"].to_list() == [5.0]


def test_no_window_of_the_faithful_protocol_counts_anomalous_false_alarms():
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300), role="nominal"),
            make_frames("anom", scores=np.full(100, 100.0), onsets=[50]),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(protocol="icst2024", fps=10, ttfs=(1,)))
    assert result.windows["eligible"].to_list() == [False] * 30
    corrected = evaluate_frames(frames, EvaluationConfig(ttfs=(1,)))
    nominal = corrected.windows.filter(pl.col("role") == "nominal")["eligible"]
    assert nominal.to_list() == [False] * 30  # false, not null


def test_faithful_frame_rate_of_a_short_run():
    # 15 frames at 10 fps: max(frame) 14 over 1 whole second -> 14 fps; under a second: none
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300), role="nominal"),
            make_frames("anom", scores=np.ones(15), onsets=[12]),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(protocol="icst2024", ttfs=(1,)))
    assert dict(result.simulations.select("simulation", "fps").iter_rows())["anom"] == 14.0
    with pytest.raises(CalibrationError, match="frame rate of at least 1 fps for simulation"):
        evaluate_frames(frames.head(300 + 9), EvaluationConfig(protocol="icst2024", ttfs=(1,)))


def test_corrected_frame_rate_from_timestamps_not_from_zero():
    # 10 frames at 10 fps starting at 20 s: 9 intervals over 0.9 s
    late = make_frames("anom", scores=np.ones(10), onsets=[8]).with_columns(pl.col("t_ns") + 20 * S)
    frames = pl.concat([make_frames("nom", scores=nominal_scores(300), role="nominal"), late])
    fps = evaluate_frames(frames, EvaluationConfig(ttfs=(1,))).simulations
    assert dict(fps.select("simulation", "fps").iter_rows())["anom"] == pytest.approx(10.0)
    single = pl.concat([frames.head(300), late.head(1)])
    with pytest.raises(CalibrationError, match="frame rate of at least 1 fps for simulation"):
        evaluate_frames(single, EvaluationConfig(ttfs=(1,)))


def test_faithful_configuration_needs_whole_frames_and_seconds():
    with pytest.raises(ConfigError, match="the icst2024 protocol counts frames: .* got 10.5$"):
        EvaluationConfig(protocol="icst2024", fps=10.5)
    with pytest.raises(ConfigError, match="needs whole-second times to failure, got 1.5$"):
        EvaluationConfig(protocol="icst2024", ttfs=(1.0, 1.5))
    assert math.isclose(EvaluationConfig(protocol="icst2024", fps=35.0).fps, 35.0)
