"""Misbehaviour scorers: one :class:`Scorer` protocol, an explicit registry, and the methods
``deep_ensemble``, ``mc_dropout``, ``selforacle`` and ``thirdeye``.

Scorers take decoded frames and return per-frame :class:`FrameScores`; they never open files
other than their model checkpoints (see :mod:`workbench.pipeline.score` for logs). Importing
this package does not import torch: each scorer module is imported when first used.
"""

from __future__ import annotations

from workbench.scoring.base import (
    MAIN_OUTPUT,
    BenchableScorer,
    BenchCase,
    FrameScores,
    Scorer,
    sample_statistics,
)
from workbench.scoring.registry import (
    REGISTRY,
    ScorerEntry,
    ScorerSpec,
    get_scorer,
    make_spec,
    parse_scorer_spec,
    registered_bench_cases,
    scorer_for_config,
    scorer_help,
    scorer_names,
)

__all__ = [
    "MAIN_OUTPUT",
    "REGISTRY",
    "BenchCase",
    "BenchableScorer",
    "FrameScores",
    "Scorer",
    "ScorerEntry",
    "ScorerSpec",
    "get_scorer",
    "make_spec",
    "parse_scorer_spec",
    "registered_bench_cases",
    "sample_statistics",
    "scorer_for_config",
    "scorer_help",
    "scorer_names",
]
