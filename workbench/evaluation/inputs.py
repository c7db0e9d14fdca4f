"""What every step of one evaluation reads: the prepared frame table and what was derived from
it once (simulations, calibration groups, scorer labels), with the protocol and configuration."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import polars as pl

    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.protocols import Protocol


@dataclass(frozen=True)
class EvaluationInputs:
    """The inputs of one evaluation, named (the steps took them as eight positional arguments).

    Attributes:
        frames: the prepared frame table (:func:`workbench.evaluation.frames.prepare_frames`).
        sims: the simulation table (:func:`workbench.evaluation.frames.simulation_table`).
        groups: the calibration groups
            (:func:`workbench.evaluation.calibration.calibration_groups`).
        labels: the scorer labels evaluated (references included).
        protocol: the protocol object, chosen once from ``config``.
        config: the evaluation configuration.
    """

    frames: pl.DataFrame
    sims: pl.DataFrame
    groups: pl.DataFrame
    labels: list[str]
    protocol: Protocol
    config: EvaluationConfig
