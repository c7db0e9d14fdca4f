"""The explicit scorer registry and the ``NAME[:key=value,...]`` scorer specification.

Adding a scorer is one new module (a frozen config dataclass and a class with ``from_files``)
and one :class:`ScorerEntry` below.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, UnknownScorerError
from workbench.names import validate_name
from workbench.scoring.base import MAIN_OUTPUT, Scorer
from workbench.scoring.deep_ensemble import DeepEnsembleConfig, DeepEnsembleScorer, member_paths
from workbench.scoring.mc_dropout import MCDropoutConfig, MCDropoutScorer
from workbench.scoring.selforacle import SelfOracleScorer, SelfOracleScorerConfig
from workbench.scoring.thirdeye import ThirdEyeConfig, ThirdEyeScorer

LABEL_OPTION = "label"


@dataclass(frozen=True)
class ScorerEntry:
    """One registered scorer: its config class, its scorer class and its default label."""

    name: str
    config_cls: type
    scorer_cls: type
    summary: str
    default_label: Callable[[Any, Path | None], str]


def _model_label(config: Any, _root: Path | None) -> str:
    return config.default_label()


def _ensemble_label(config: DeepEnsembleConfig, root: Path | None) -> str:
    return f"de{len(member_paths(config, root))}"


REGISTRY: dict[str, ScorerEntry] = {
    entry.name: entry
    for entry in (
        ScorerEntry("deep_ensemble", DeepEnsembleConfig, DeepEnsembleScorer, "variance across N DAVE-2 members", _ensemble_label),
        ScorerEntry("mc_dropout", MCDropoutConfig, MCDropoutScorer, "variance of S MC-Dropout passes", _model_label),
        ScorerEntry("selforacle", SelfOracleScorerConfig, SelfOracleScorer, "VAE reconstruction error (baseline)", _model_label),
        ScorerEntry("thirdeye", ThirdEyeConfig, ThirdEyeScorer, "SmoothGrad attention-map scores (baseline)", _model_label),
    )
}


def scorer_names() -> list[str]:
    """Every registered scorer name."""
    return sorted(REGISTRY)


def get_scorer(name: str) -> ScorerEntry:
    """The registry entry of ``name``, or :class:`UnknownScorerError` listing the known ones."""
    entry = REGISTRY.get(name)
    if entry is None:
        raise UnknownScorerError(name, scorer_names())
    return entry


@dataclass(frozen=True)
class ScorerSpec:
    """A scorer as requested: registry name, frozen config, and the label of its channels.

    Attributes:
        name: registry name.
        config: the scorer's frozen config.
        label: base label; the channel of output ``o`` is ``label`` (main output) or ``label_o``.
    """

    name: str
    config: Any
    label: str
    outputs: tuple[str, ...] = field(default=(MAIN_OUTPUT,))

    def output_labels(self) -> dict[str, str]:
        """Output name -> channel label (``thirdeye`` -> ``thirdeye_avg``, ``thirdeye_avg_grad``)."""
        return {o: self.label if o == MAIN_OUTPUT else f"{self.label}_{o}" for o in self.outputs}

    def config_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self.config)

    def build(self, root: Path | None = None) -> Scorer:
        """Load the model files and build the scorer."""
        return get_scorer(self.name).scorer_cls.from_files(self.config, root)

    def model_paths(self, root: Path | None = None) -> list[Path]:
        """The model files this scorer reads (without loading them)."""
        return get_scorer(self.name).scorer_cls.model_paths(self.config, root)


def validate_label(label: str) -> str:
    """Labels become topic and column names (``/uncertainty/<label>``): [A-Za-z0-9_.-] only."""
    return validate_name(label)


def _convert(text: str, kind: Any, option: str, scorer: str) -> Any:
    args = typing.get_args(kind)
    if type(None) in args:
        if text.lower() in ("none", "null", ""):
            return None
        kind = next(a for a in args if a is not type(None))
    try:
        if kind is bool:
            lowered = text.lower()
            if lowered in ("1", "true", "yes", "on"):
                return True
            if lowered in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        return str(text)
    except ValueError:
        raise ConfigError(f"scorer '{scorer}': option {option}={text!r} is not a valid {getattr(kind, '__name__', kind)}") from None


def parse_scorer_spec(text: str, root: Path | None = None) -> ScorerSpec:
    """``"mc_dropout:samples=64,rate=0.1,label=mcd64"`` -> :class:`ScorerSpec`.

    The options are the fields of the scorer's config dataclass, plus ``label``. Without a label
    the scorer's default applies (``de5``, ``mcd_s32``, ``selforacle``, ``thirdeye``).
    """
    name, _, options = text.strip().partition(":")
    entry = get_scorer(name.strip())
    hints = typing.get_type_hints(entry.config_cls)
    known = [f.name for f in dataclasses.fields(entry.config_cls)]
    values: dict[str, Any] = {}
    label: str | None = None
    for item in (o.strip() for o in options.split(",")):
        if not item:
            continue
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq:
            raise ConfigError(f"scorer '{entry.name}': option '{item}' should be key=value")
        if key == LABEL_OPTION:
            label = raw.strip()
            continue
        if key not in known:
            raise ConfigError(
                f"scorer '{entry.name}': unknown option '{key}'. Options: {', '.join(known + [LABEL_OPTION])}"
            )
        values[key] = _convert(raw.strip(), hints[key], key, entry.name)
    config = entry.config_cls(**values)
    return make_spec(entry.name, config, label, root)


def make_spec(
    name: str, config: Any, label: str | None = None, root: Path | None = None
) -> ScorerSpec:
    """A :class:`ScorerSpec` from a config object (the default label unless ``label`` is given)."""
    entry = get_scorer(name)
    if not isinstance(config, entry.config_cls):
        raise ConfigError(f"scorer '{name}' takes a {entry.config_cls.__name__}, got {type(config).__name__}")
    chosen = validate_label(label if label is not None else entry.default_label(config, root))
    return ScorerSpec(name=name, config=config, label=chosen, outputs=tuple(entry.scorer_cls.outputs))
