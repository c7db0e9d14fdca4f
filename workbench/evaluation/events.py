"""Edges of boolean per-frame series: failure onsets (and alarm starts), one definition for
every layer (evaluation, info, ingest, the viewer)."""

from __future__ import annotations

import numpy as np


def _as_bool(flags: np.ndarray) -> np.ndarray:
    values = np.asarray(flags)
    if values.dtype == object:  # a polars Boolean column with nulls
        return np.array([v is not None and bool(v) for v in values], dtype=bool)
    if values.dtype.kind == "f":
        return values > 0  # NaN > 0 is false: NaN counts as false
    return values.astype(bool)


def rising_edges(flags: np.ndarray) -> np.ndarray:
    """Frame indexes ``f >= 1`` with ``flags[f-1]`` false and ``flags[f]`` true.

    Args:
        flags: ``(n,)`` bool-like; null (None) and NaN count as false.
    """
    values = _as_bool(flags)
    return np.flatnonzero(~values[:-1] & values[1:]) + 1


def onset_frames(off_track: np.ndarray) -> np.ndarray:
    """Failure onsets: frames ``f`` with ``off_track[f-1] == 0`` and ``off_track[f] == 1``
    (PROTOCOL.md); a run that starts off track has no onset at frame 0."""
    return rising_edges(off_track)


def onset_mask(off_track: np.ndarray, first_of_run: np.ndarray | None = None) -> np.ndarray:
    """The onsets of :func:`onset_frames` as a per-frame flag, for one run or several laid end
    to end.

    Args:
        off_track: ``(n,)`` bool-like off-track series (null and NaN count as on track).
        first_of_run: ``(n,)`` bool, true at the first frame of each run when several runs are
            concatenated: that frame is never an onset (it has no predecessor in its run).

    Returns:
        ``(n,)`` bool, true at every onset.
    """
    mask = np.zeros(len(off_track), dtype=bool)
    mask[onset_frames(off_track)] = True
    if first_of_run is not None:
        mask &= ~np.asarray(first_of_run, dtype=bool)
    return mask
