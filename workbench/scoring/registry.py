"""The explicit scorer registry and the ``NAME[:key=value,...]`` scorer specification.

Adding a scorer is one new module and one :class:`ScorerEntry` in :data:`REGISTRY` below (see
docs/extending.md): the ``score --scorer`` help, the benchmark's cases and the shared scorer
tests take every registered scorer from here. A scorer module has one shape:

- ``CONFIG``: its frozen config dataclass (the options of ``--scorer NAME:key=value``), with a
  ``default_label()`` method, or a module function ``default_label(config, root)``;
- ``SCORER``: its class (``outputs``, ``from_files``, ``model_paths``, ``with_random_weights``,
  ``flops_per_frame``, ``model_bytes``; see :class:`workbench.scoring.base.BenchableScorer`),
  optionally the class method ``estimated_flops(config, root)``: ``flops_per_frame`` without
  building the scorer, which orders the tasks of a distributed ``score``;
- ``BENCH_CASES``: the :class:`~workbench.scoring.base.BenchCase` s ``bench scorers`` times.

The modules are imported on first use, so that listing the scorers (the CLI help) does not
import torch.
"""

from __future__ import annotations

import dataclasses
import importlib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from workbench.contract import repeated
from workbench.errors import ConfigError, UnknownScorerError
from workbench.names import validate_name
from workbench.scoring.base import MAIN_OUTPUT, BenchCase, Scorer

LABEL_OPTION = "label"


@dataclass(frozen=True)
class ScorerEntry:
    """One registered scorer: its name, what it scores, and the module that implements it.

    Attributes:
        name: registry name (``NAME`` of ``--scorer NAME:...``).
        summary: what it scores, in a few words (the CLI help).
        module: import path of the scorer module (``CONFIG``, ``SCORER``, ``BENCH_CASES``);
            empty = ``workbench.scoring.<name>``.
    """

    name: str
    summary: str
    module: str = ""

    @property
    def implementation(self) -> ModuleType:
        """The scorer module (imported now if it was not yet)."""
        return importlib.import_module(self.module or f"workbench.scoring.{self.name}")

    @property
    def config_cls(self) -> type:
        """The frozen config dataclass."""
        return self.implementation.CONFIG

    @property
    def scorer_cls(self) -> Any:
        """The scorer class (a :class:`Scorer` with the class methods ``from_files``,
        ``model_paths`` and ``with_random_weights``, which the protocol cannot declare)."""
        return self.implementation.SCORER

    @property
    def bench_cases(self) -> tuple[BenchCase, ...]:
        """What ``workbench bench scorers`` times (each a config of :attr:`config_cls`)."""
        cases = tuple(self.implementation.BENCH_CASES)
        for case in cases:
            if type(case.config) is not self.config_cls:
                raise ConfigError(
                    f"scorer '{self.name}': bench case {case.name} has a "
                    f"{type(case.config).__name__}, expected a {self.config_cls.__name__}"
                )
        return cases

    def default_label(self, config: Any, root: Path | None) -> str:
        """The label of a spec that gives none (``de5``, ``mcd_s32``, ...)."""
        custom = getattr(self.implementation, "default_label", None)
        return custom(config, root) if custom is not None else config.default_label()

    def random_scorer(self, config: Any) -> Scorer:
        """The scorer of ``config`` on randomly initialised models (benchmarks)."""
        return self.scorer_cls.with_random_weights(config)


REGISTRY: dict[str, ScorerEntry] = {
    entry.name: entry
    for entry in (
        ScorerEntry("deep_ensemble", "variance across N DAVE-2 members"),
        ScorerEntry("mc_dropout", "variance of S MC-Dropout passes"),
        ScorerEntry("selforacle", "VAE reconstruction error, a baseline"),
        ScorerEntry("thirdeye", "SmoothGrad attention-map scores, a baseline"),
        ScorerEntry("laplace", "last-layer Laplace predictive variance, one pass"),
        ScorerEntry("feature_knn", "k-th nearest nominal frame in feature space, one pass"),
        ScorerEntry("feature_mahalanobis", "Mahalanobis distance in feature space, one pass"),
        ScorerEntry("metamorphic", "disagreement on mirrored and darkened copies"),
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


def scorer_for_config(config: Any) -> ScorerEntry:
    """The registry entry whose config class ``config`` is."""
    for entry in REGISTRY.values():
        if type(config) is entry.config_cls:
            return entry
    raise ConfigError(f"no registered scorer takes a {type(config).__name__}")


def registered_bench_cases(quick: bool = False) -> tuple[BenchCase, ...]:
    """Every registered scorer's bench cases of the full (or quick) set, in registry order."""
    cases = tuple(
        case
        for entry in REGISTRY.values()
        for case in entry.bench_cases
        if (case.quick if quick else case.full)
    )
    names = [case.name for case in cases]
    clashes = repeated(names)
    if clashes:
        raise ConfigError(f"bench cases with the same row name: {', '.join(clashes)}")
    return cases


def scorer_help() -> str:
    """The help text of ``--scorer``, listing every registered scorer."""
    names = "; ".join(f"{name} ({REGISTRY[name].summary})" for name in scorer_names())
    return (
        f"NAME[:key=value,...], repeatable. Names: {names}. Options are the fields of the "
        "scorer's config (e.g. mc_dropout:samples=64,rate=0.1) plus label=... (default: the "
        "scorer's own, e.g. de5, mcd_s32, selforacle, thirdeye_avg/_avg_grad). "
        "See docs/scoring.md."
    )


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
        """Output name -> channel label (``thirdeye``: ``thirdeye_avg``, ``thirdeye_avg_grad``)."""
        return {o: self.label if o == MAIN_OUTPUT else f"{self.label}_{o}" for o in self.outputs}

    def config_dict(self) -> dict[str, Any]:
        """The config as the scorer record holds it: every field, except those the config
        class lists in ``RECORD_OMITS_DEFAULTS`` while they hold their default (options added
        later, so that records written before them stay the same)."""
        config = dataclasses.asdict(self.config)
        omitted = getattr(type(self.config), "RECORD_OMITS_DEFAULTS", ())
        for f in dataclasses.fields(self.config):
            if f.name in omitted and config[f.name] == f.default:
                del config[f.name]
        return config

    def build(self, root: Path | None = None) -> Scorer:
        """Load the model files and build the scorer."""
        return get_scorer(self.name).scorer_cls.from_files(self.config, root)

    def model_paths(self, root: Path | None = None) -> list[Path]:
        """The model files this scorer reads (without loading them)."""
        return get_scorer(self.name).scorer_cls.model_paths(self.config, root)

    def estimated_flops(self, root: Path | None = None) -> float:
        """The scorer's FLOPs per frame from its config and the headers of its model files,
        no model loaded (what orders distributed tasks); 1 for a scorer class without an
        ``estimated_flops(config, root)`` class method."""
        estimate = getattr(get_scorer(self.name).scorer_cls, "estimated_flops", None)
        return float(estimate(self.config, root)) if estimate is not None else 1.0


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
        raise ConfigError(
            f"scorer '{scorer}': option {option}={text!r} is not a valid "
            f"{getattr(kind, '__name__', kind)}"
        ) from None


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
                f"scorer '{entry.name}': unknown option '{key}'. "
                f"Options: {', '.join(known + [LABEL_OPTION])}"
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
        raise ConfigError(
            f"scorer '{name}' takes a {entry.config_cls.__name__}, got {type(config).__name__}"
        )
    chosen = validate_label(label if label is not None else entry.default_label(config, root))
    return ScorerSpec(
        name=name, config=config, label=chosen, outputs=tuple(entry.scorer_cls.outputs)
    )
