"""Misbehaviour scorers: one :class:`Scorer` protocol, an explicit registry, and the methods
``deep_ensemble``, ``mc_dropout``, ``selforacle`` and ``thirdeye``.

Scorers take decoded frames and return per-frame :class:`FrameScores`; they never open files
other than their model checkpoints (see :mod:`workbench.pipeline.score` for logs).
"""

from __future__ import annotations

from workbench.scoring.base import MAIN_OUTPUT, FrameScores, Scorer, sample_statistics
from workbench.scoring.registry import (
    REGISTRY,
    ScorerEntry,
    ScorerSpec,
    get_scorer,
    make_spec,
    parse_scorer_spec,
    scorer_names,
)

__all__ = [
    "MAIN_OUTPUT",
    "REGISTRY",
    "FrameScores",
    "Scorer",
    "ScorerEntry",
    "ScorerSpec",
    "get_scorer",
    "make_spec",
    "parse_scorer_spec",
    "sample_statistics",
    "scorer_names",
]
