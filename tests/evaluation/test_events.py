"""Edges of per-frame flags: the one onset rule of every layer (PROTOCOL.md, "Failures")."""

from __future__ import annotations

import numpy as np
import polars as pl

from workbench.contract import onset_frames, onset_mask, rising_edges


def test_rising_edges_by_hand():
    flags = np.array([True, True, False, True, True, False, False, True])
    # frame 0 is true but has no predecessor: not an edge
    assert rising_edges(flags).tolist() == [3, 7]
    assert rising_edges(np.array([False, True])).tolist() == [1]
    assert rising_edges(np.array([True])).tolist() == []
    assert rising_edges(np.array([], dtype=bool)).tolist() == []


def test_onsets_of_an_off_track_series_of_zeros_and_ones():
    off = np.array([0, 0, 1, 1, 0, 1], dtype=np.int64)
    assert onset_frames(off).tolist() == [2, 5]
    assert onset_frames(np.array([1, 1, 0], dtype=np.int64)).tolist() == []


def test_null_and_nan_count_as_false():
    # a polars Boolean column with nulls comes out of to_numpy() as an object array
    with_nulls = pl.Series([False, True, None, True, False, None], dtype=pl.Boolean).to_numpy()
    assert with_nulls.dtype == object
    assert rising_edges(with_nulls).tolist() == [1, 3]
    assert rising_edges(np.array([], dtype=object)).tolist() == []
    assert rising_edges(np.array([np.nan, 1.0, np.nan, 0.5, 0.0, 2.0])).tolist() == [1, 3, 5]
    # a float series is "on" where it is > 0
    assert rising_edges(np.array([-1.0, 0.0, 1.0])).tolist() == [2]


def test_onset_mask_of_runs_laid_end_to_end_is_a_boolean_flag():
    off = np.array([0, 1, 1, 0, 1], dtype=np.int64)
    mask = onset_mask(off)
    assert mask.dtype == bool and mask.tolist() == [False, True, False, False, True]
    # the second run starts at frame 4: off track from its first frame, which is no onset
    first = np.array([1, 0, 0, 0, 1], dtype=np.int64)
    assert onset_mask(off, first_of_run=first).tolist() == [False, True, False, False, False]
