"""Default settings, one declaration each: the library's configurations take their defaults from
here and the CLI's flags show the same values.

This module imports nothing, so the CLI reads it at start without loading polars or torch.
"""

from __future__ import annotations

# -- evaluation (workbench.evaluation.config, `evaluate`, `replicate`) ------------------------

DEFAULT_PROTOCOL = "corrected"  # a name registered in workbench.evaluation.protocols
DEFAULT_CONFIDENCES = (0.95, 0.99, 0.999, 0.9999, 0.99999)
DEFAULT_TTFS = (1.0, 2.0, 3.0)
DEFAULT_AGGREGATION = "max"
WARMUP_S = 2.0
# the cluster bootstrap of the intervals (workbench.evaluation.uncertainty.BootstrapConfig)
BOOTSTRAP_REPLICATES = 1000
BOOTSTRAP_SEED = 0
BOOTSTRAP_CLUSTER_BY = "family"

# -- the operating point: one confidence level where a single threshold is drawn or acted on
# (the online monitor, the viewer's thresholds, the demo's summary)

OPERATING_CONFIDENCE = 0.999

# -- the online monitor and its fail-safe (workbench.monitoring.failsafe, `simulate --monitor`,
# `study failsafe`)

CALIBRATION_METHOD = "gamma"  # or "conformal" (workbench.evaluation.calibration.METHODS)
SAFE_SPEED = 3.0  # m/s while a slow or handover fail-safe is engaged
QUIET_S = 2.0  # seconds the window maximum must stay below the release threshold
MIN_HOLD_S = 3.0  # shortest intervention, seconds
MAX_STOP_S = 30.0  # stop mode: seconds engaged after which the run ends stranded
FALLBACK = "lanekeeper"  # handover mode: who steers
# the CLI's release threshold (hysteresis); the library's MonitorOptions default is None (the
# engage threshold releases too)
RELEASE_CONFIDENCE = 0.95

# -- scoring and ingest (`score`, `ingest udacity`, `ingest` of other sources)

SCORE_BATCH_SIZE = 64  # frames decoded and scored at once
SCORE_EXECUTOR = "local"
UDACITY_BENCHMARK = "udacity"
INGESTED_BENCHMARK = "ingested"

# -- training recipes (workbench.models.training.TrainConfig, SelfOracleTraining, `train`)

DAVE2_EPOCHS = 50  # the most; early stopping usually ends sooner
DAVE2_BATCH_SIZE = 128
DAVE2_LEARNING_RATE = 1e-4
DAVE2_PATIENCE = 5
DAVE2_MIN_DELTA = 1e-4
AUGMENT_PROBABILITY = 0.6
SELFORACLE_EPOCHS = 10
SELFORACLE_BATCH_SIZE = 64
SELFORACLE_LEARNING_RATE = 1e-4
SELFORACLE_KL_WEIGHT = 0.0  # upstream's track1-MSE-latent2: no KL term
DEMO_SELFORACLE_EPOCHS = 8  # the demo's short VAE training


def csv(values: tuple[float, ...]) -> str:
    """The comma-separated text of a flag that takes a list (``0.95,0.99`` and ``1,2,3``)."""
    return ",".join(f"{v:g}" for v in values)
