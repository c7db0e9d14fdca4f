"""Edges of boolean per-frame series: failure onsets (and alarm starts), one definition for
every layer (info, ingest, the viewer)."""

from __future__ import annotations

import numpy as np


def rising_edges(flags: np.ndarray) -> np.ndarray:
    """Frame indexes ``f >= 1`` with ``flags[f-1]`` false and ``flags[f]`` true.

    Args:
        flags: ``(n,)`` bool-like; null (None) and NaN count as false.
    """
    values = np.asarray(flags)
    if values.dtype == object:  # a polars Boolean column with nulls
        values = np.array([v is not None and bool(v) for v in values], dtype=bool)
    elif values.dtype.kind == "f":
        values = np.nan_to_num(values, nan=0.0) > 0
    else:
        values = values.astype(bool)
    return np.flatnonzero(~values[:-1] & values[1:]) + 1


def onset_frames(off_track: np.ndarray) -> np.ndarray:
    """Failure onsets: frames ``f`` with ``off_track[f-1] == 0`` and ``off_track[f] == 1``
    (PROTOCOL.md); a run that starts off track has no onset at frame 0."""
    return rising_edges(off_track)
