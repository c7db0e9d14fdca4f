"""A tiny synthetic benchmark study v3 evaluated by the real evaluation (both protocols, the
``always_anomalous`` reference, a cluster bootstrap), for the study scripts' tests.

Runs are named by set as campaigns/benchmark-v3.toml names them (``nominal-``, ``ramp-``,
``fixed-``, ``grip-``, ``mutant-``, ``sensor-``). Scorers:

- ``de5`` and ``de5_seed1``: a predictor: nominal-like scores except in the 4 s before each
  onset, where they jump far above every nominal window (seed 1 a little noisier): its
  detection windows at every TTF (1 to 3 s) hold the jump;
- ``mcd_s32``: a condition detector: every frame of an anomalous run scores high, before a
  failure no higher than elsewhere (it alarms on the condition, not the failure);
- ``laplace`` (``single_pass=True``): the predictor's scores, for a v3-only label.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.evaluation import EvaluationConfig
from workbench.evaluation.uncertainty import BootstrapConfig
from workbench.io.tables import write_results
from workbench.pipeline.evaluate import run_protocols

ANOMALOUS = (
    "ramp-fog-8ms-0m",
    "ramp-snow-8ms-0m",
    "fixed-fog-0.5-lake",
    "fixed-rain-0.5-lake",
    "grip-rain-1-10ms",
    "grip-wet-1-8ms",
    "mutant-x-lake",
    "sensor-latency-lake",
    "sensor-shadow-twisty",
)
ONSETS = (80, 170)
N_FRAMES = 200


def _predictor(rng: np.random.Generator, noise: float) -> np.ndarray:
    scores = rng.gamma(4.0, 0.25 * noise, N_FRAMES)
    for onset in ONSETS:
        scores[onset - 40 : onset] = 50.0 + rng.random(40)
    return scores


def study_frames(names: tuple[str, ...] = ANOMALOUS, single_pass: bool = False) -> pl.DataFrame:
    """The frame table: two nominal runs, then one anomalous run per name (onsets at 8 s and
    17 s of 20 s at 10 fps)."""
    rng = np.random.default_rng(0)
    labels = ("de5", "de5_seed1", "mcd_s32") + (("laplace",) if single_pass else ())
    parts = [
        make_frames(
            name,
            scores={label: nominal_scores(400, seed=i + k) for k, label in enumerate(labels)},
            role="nominal",
        )
        for i, name in enumerate(("nominal-lake-normal", "nominal-oval-normal"))
    ]
    for name in names:
        scores = {
            "de5": _predictor(rng, 1.0),
            "de5_seed1": _predictor(rng, 1.5),
            "mcd_s32": 20.0 + rng.random(N_FRAMES),
        }
        if single_pass:
            scores["laplace"] = scores["de5"].copy()
        parts.append(make_frames(name, scores=scores, onsets=ONSETS))
    return pl.concat(parts)


def write_study(
    folder: Path,
    frames: pl.DataFrame | None = None,
    *,
    bootstrap: int = 200,
    confidences: tuple[float, ...] = (0.95, 0.999),
) -> Path:
    """Evaluate ``frames`` (default :func:`study_frames`) under both protocols with
    ``always_anomalous`` and a ``bootstrap``-replicate cluster bootstrap (by simulation) and
    write the results folder ``folder``."""
    config = EvaluationConfig(confidences=confidences, ttfs=(1.0, 2.0, 3.0))
    tables = run_protocols(
        study_frames() if frames is None else frames,
        config,
        ("icst2024", "corrected"),
        references=("always_anomalous",),
        bootstrap=BootstrapConfig(n=bootstrap, seed=0, cluster_by="simulation"),
    )
    write_results(folder, tables, {"command": "evaluate"})
    return folder
