"""The evaluation configuration: protocol, confidence levels, times to failure, calibration
groups."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from workbench.defaults import DEFAULT_AGGREGATION, DEFAULT_CONFIDENCES, DEFAULT_TTFS, WARMUP_S
from workbench.errors import ConfigError
from workbench.evaluation.protocols import DEFAULT_PROTOCOL, canonical_name, get_protocol
from workbench.evaluation.windows import AGGREGATIONS


@dataclass(frozen=True)
class EvaluationConfig:
    """How to evaluate a set of simulations (``shared/design/PROTOCOL.md``).

    Attributes:
        protocol: ``"corrected"`` (default) or ``"icst2024"`` (faithful to the replication
            package of the paper): a name of ``workbench.evaluation.protocols`` or an alias
            (``"workbench"``, the corrected protocol's former name), stored as the name.
        confidences: Gamma quantile levels, each in (0, 1).
        ttfs: times to failure in seconds (the faithful protocol needs ``fps * ttf`` whole).
        aggregation: ``"max"`` or ``"mean"`` of the scores in a window.
        fps: faithful protocol only (the corrected one measures it): a fixed frame rate (35
            reproduces the published ``35_fps`` results); ``None`` = per simulation
            ``max(frame) // max(time in s)``.
        calibration: benchmark -> names of the nominal simulations that calibrate it; ``None``
            = each benchmark is calibrated on its own nominal simulations.
        window_s: corrected protocol: window length, seconds of simulation time.
        guard_s: corrected protocol: windows that start less than this before an onset (or hold
            an off-track frame) are not counted as false alarms on anomalous runs.
        warmup_s: the first seconds of every run, the simulator's transient (the car starts at
            cruising speed): first alarms are taken after it, alarms in it counted apart
            (``alarms`` table).
        exclude_warmup: also take the warm-up out of detection and false-alarm counts.
    """

    protocol: str = DEFAULT_PROTOCOL
    confidences: tuple[float, ...] = DEFAULT_CONFIDENCES
    ttfs: tuple[float, ...] = DEFAULT_TTFS
    aggregation: str = DEFAULT_AGGREGATION
    fps: float | None = None
    calibration: Mapping[str, tuple[str, ...]] | None = field(default=None, hash=False)
    window_s: float = 1.0
    guard_s: float = 3.0
    warmup_s: float = WARMUP_S
    exclude_warmup: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "protocol", canonical_name(self.protocol))
        if self.aggregation not in AGGREGATIONS:
            raise ConfigError(
                f"aggregation must be one of {', '.join(AGGREGATIONS)}, got '{self.aggregation}'"
            )
        object.__setattr__(self, "confidences", tuple(float(c) for c in self.confidences))
        object.__setattr__(self, "ttfs", tuple(float(s) for s in self.ttfs))
        if not self.confidences:
            raise ConfigError("at least one confidence level is needed")
        for c in self.confidences:
            if not 0.0 < c < 1.0:
                raise ConfigError(f"confidence levels must lie strictly between 0 and 1, got {c}")
        if len(set(self.confidences)) != len(self.confidences):
            raise ConfigError(f"confidence levels repeat: {self.confidences}")
        if not self.ttfs:
            raise ConfigError("at least one time to failure is needed")
        for s in self.ttfs:
            if not s >= 1.0 or not math.isfinite(s):
                raise ConfigError(
                    f"times to failure must be >= 1 s (the window is [onset-s, onset-s+1)), got {s}"
                )
        if len(set(self.ttfs)) != len(self.ttfs):
            raise ConfigError(f"times to failure repeat: {self.ttfs}")
        if self.fps is not None and not 0 < self.fps < float("inf"):
            raise ConfigError(f"fps must be a finite number > 0, got {self.fps}")
        get_protocol(self.protocol).check_config(self)
        if self.window_s <= 0:
            raise ConfigError(f"window_s must be > 0, got {self.window_s}")
        if self.guard_s < 0:
            raise ConfigError(f"guard_s must be >= 0, got {self.guard_s}")
        if not 0 <= self.warmup_s < float("inf"):
            raise ConfigError(f"warmup_s must be a finite number >= 0, got {self.warmup_s}")
        if self.calibration is not None:
            fixed = {}
            for benchmark, sims in self.calibration.items():
                sims = (sims,) if isinstance(sims, str) else tuple(sims)
                if not sims:
                    raise ConfigError(
                        f"calibration of benchmark '{benchmark}' names no nominal simulation"
                    )
                fixed[str(benchmark)] = sims
            object.__setattr__(self, "calibration", fixed)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (written into ``run.json``)."""
        return {
            "protocol": self.protocol,
            "confidences": list(self.confidences),
            "ttfs": list(self.ttfs),
            "aggregation": self.aggregation,
            "fps": self.fps,
            "calibration": None
            if self.calibration is None
            else {k: list(v) for k, v in self.calibration.items()},
            "window_s": self.window_s,
            "guard_s": self.guard_s,
            "warmup_s": self.warmup_s,
            "exclude_warmup": self.exclude_warmup,
        }
