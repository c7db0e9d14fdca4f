"""The vocabulary that io/, sim/ and evaluation/ share, each rule defined once here.

The frame table's columns and roles, a run's default role, a failure's onset and the check for
names that would clash. This module sits below those layers and imports only numpy: the
simulator records onsets by the rule that the evaluation counts them by, and the evaluation
knows the reader's columns without importing io (``shared/design/ARCHITECTURE.md``, Layers).
"""

from __future__ import annotations

import re

import numpy as np

# ---------------------------------------------------------------------------------------------
# The frame table (one row per camera frame; FrameTable.with_identity() and the evaluation)

SIMULATION = "simulation"
BENCHMARK = "benchmark"
ROLE = "role"
FRAME = "frame"
T_NS = "t_ns"
OFF_TRACK_COLUMN = "off_track"
CTE_COLUMN = "cte"
CONDITION_NAME = "condition"
CONDITION_INTENSITY = "condition_intensity"
SCORE_PREFIX = "score:"  # score:<label> (and score:<label>:<field> for a message's other fields)

IDENTITY = (SIMULATION, BENCHMARK, ROLE)
REQUIRED = (*IDENTITY, FRAME, T_NS, OFF_TRACK_COLUMN)
# kept when present (simulator logs): the weather and its intensity, for per-condition and
# per-intensity views of the results, and the cross-track error; no rule of the evaluation
# reads them, the reference methods (workbench.evaluation.references) score with them
OPTIONAL = (CONDITION_NAME, CONDITION_INTENSITY, CTE_COLUMN)
NS_PER_S = 1_000_000_000


def score_column(label: str, field: str | None = None) -> str:
    """Frame-table column of a scorer's score (``score:de5``) or of another field of its
    messages (``score:de5:mean``)."""
    return f"{SCORE_PREFIX}{label}" if field is None else f"{SCORE_PREFIX}{label}:{field}"


def score_labels(columns: list[str] | tuple[str, ...]) -> list[str]:
    """Scorer labels of the ``score:<label>`` columns (not ``score:<label>:<field>``), in
    column order."""
    return [
        c[len(SCORE_PREFIX) :]
        for c in columns
        if c.startswith(SCORE_PREFIX) and ":" not in c[len(SCORE_PREFIX) :]
    ]


# ---------------------------------------------------------------------------------------------
# Roles

ROLES = ("nominal", "anomalous")
NOMINAL_CONDITIONS = ("", "nominal")


def default_role(*, condition: str | None = None, name: str = "") -> str:
    """The role of a run whose role is not given.

    A run driven in a known condition is ``nominal`` in the nominal condition and
    ``anomalous`` in any other. Where the condition is not known (a log recorded elsewhere, such
    as a Udacity CSV), the name decides: ``nominal`` when it says nominal or normal.
    """
    if condition is not None:
        return "nominal" if condition.strip().lower() in NOMINAL_CONDITIONS else "anomalous"
    return "nominal" if re.search(r"nominal|normal", name, re.IGNORECASE) else "anomalous"


# ---------------------------------------------------------------------------------------------
# Failure onsets: edges of boolean per-frame series (evaluation, info, ingest, the simulator's
# episode summary, the viewer)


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


# ---------------------------------------------------------------------------------------------
# Names that would clash (output files, channel labels, simulations, bench rows)


def repeated(values: list[str]) -> list[str]:
    """The values that occur more than once, sorted (names that would clash)."""
    return sorted({v for v in values if values.count(v) > 1})
