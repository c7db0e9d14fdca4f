"""What an evaluation protocol decides: the one interface every protocol object implements.

The steps every protocol shares (validation, calibration groups, the Gamma fit, scoring the
detection windows, counting, the summary, AUCs) live in the modules of
:mod:`workbench.evaluation`; they ask the protocol object for the rest.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import polars as pl

from workbench.evaluation.metrics import defined_ratio

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig


class Protocol(ABC):
    """One evaluation protocol (``shared/design/PROTOCOL.md``); stateless, configured per call.

    Attributes:
        name: the name result tables carry in their ``protocol`` column.
        aliases: older names accepted on input (command line, configurations, result tables).
        description: what it is, in a few words.
        reproduces_published: its results are checked against a replication package's
            published ones (``replicate``'s ``conformance`` table).
    """

    name: ClassVar[str]
    aliases: ClassVar[tuple[str, ...]] = ()
    description: ClassVar[str]
    reproduces_published: ClassVar[bool] = False

    def check_config(self, config: EvaluationConfig) -> None:
        """Raise ``ConfigError`` when ``config`` cannot be evaluated with this protocol (every
        configuration can, unless a protocol says otherwise)."""
        return None

    @abstractmethod
    def frame_rate(self, config: EvaluationConfig) -> pl.Expr:
        """The fps of each simulation, an expression over the columns ``n_frames``,
        ``t_first_ns``, ``t_last_ns`` and ``max_frame`` of the simulation table (null when it
        is undefined)."""

    @abstractmethod
    def windows(
        self,
        df: pl.DataFrame,
        sims: pl.DataFrame,
        labels: list[str],
        groups: pl.DataFrame,
        config: EvaluationConfig,
    ) -> pl.DataFrame:
        """The window aggregates the thresholds are fitted on and false alarms are counted on.

        Args:
            df: the prepared frame table (``workbench.evaluation.frames.prepare_frames``).
            sims: the simulation table (with this protocol's ``fps``).
            labels: scorer labels.
            groups: ``(benchmark, simulation)`` calibration pairs.
            config: the evaluation configuration.

        Returns:
            The columns of ``WINDOW_COLUMNS`` but ``protocol``; ``eligible`` marks the windows
            of anomalous runs that count as possible false alarms.
        """

    @abstractmethod
    def detection_windows(
        self,
        off_track: np.ndarray,
        t_ns: np.ndarray,
        onset_pos: np.ndarray,
        onset_t_ns: np.ndarray,
        fps: float,
        ttf: float,
        config: EvaluationConfig,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The detection window of each failure of one simulation at one time to failure.

        Args:
            off_track: ``(n,)`` int64 off-track series of the simulation.
            t_ns: ``(n,)`` its frame timestamps.
            onset_pos: ``(k,)`` row of each onset within the simulation, in order.
            onset_t_ns: ``(k,)`` time of each onset.
            fps: the simulation's frame rate under this protocol.
            ttf: time to failure, seconds.
            config: the evaluation configuration.

        Returns:
            ``(lo, hi, reason)``: the window is rows ``[lo, hi)`` of the simulation; ``reason``
            is None for a detectable failure, else why it is not (``before_start``,
            ``overlaps_failure``, ``no_frames``).
        """

    @abstractmethod
    def compared_score(self, config: EvaluationConfig) -> pl.Expr:
        """What is compared with the threshold, over the scored detectable failures of a
        scorer sorted by (simulation, ttf, failure) with ``window_score`` (the aggregate of the
        failure's own window), ``_sum`` and ``_n`` (sum and count of its scored frames)."""

    @abstractmethod
    def false_alarms(self, counts: pl.DataFrame) -> pl.DataFrame:
        """Add ``fp`` and ``tn`` to rows holding ``fp_nominal``, ``tn_nominal``,
        ``fp_anomalous`` and ``tn_anomalous``."""

    def metric_value(self, num: pl.Expr, den: pl.Expr, tp: pl.Expr, defined: pl.Expr) -> pl.Expr:
        """How a ratio of the counts is written in the per-simulation and micro rows: by
        default ``num / den`` where the metric is defined and null elsewhere (PROTOCOL.md,
        "Aggregation"; FPR is then ``FP / (FP + TN)`` whatever TP is)."""
        return defined_ratio(num, den, tp, defined)  # pragma: no mutate (reads no `tp`)

    def frame_label_span(self, fps: float, ttf: float) -> int:
        """Frames before an onset that the per-frame AUC labels positive: ``fps * ttf`` at
        the simulation's own frame rate."""
        return int(round(fps * ttf))
