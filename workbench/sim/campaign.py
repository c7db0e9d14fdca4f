"""What ``simulate`` records: one run (:class:`RunSpec`) and the campaign files that expand
into many (:func:`load_campaign`; the format is documented in ``campaigns/README.md``)."""

from __future__ import annotations

import itertools
import string
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from workbench.contract import ROLES, default_role
from workbench.errors import ConfigError, link_loop, no_such
from workbench.names import to_name, validate_name
from workbench.resources import shipped_model
from workbench.sim.episode import EpisodeSpec

EXPERT = "expert"
MAX_NAME_BYTES = 255 - len(".mcap")  # NAME_MAX of the log's file name
DEFAULT_NAME = "{driver}-{track}-{condition}-{direction}-s{seed}"


@dataclass(frozen=True)
class RunSpec:
    """One simulation to record.

    Attributes:
        name: the log's simulation name (also its file name in a campaign).
        benchmark: benchmark the run belongs to.
        role: ``nominal`` or ``anomalous``.
        driver: ``expert`` or the path of a trained model, as written by the user.
        episode: what is simulated.
        driver_path: the resolved model path (None for the expert).
        expert_noise: steering noise of the expert driver.
    """

    name: str
    benchmark: str
    role: str
    driver: str
    episode: EpisodeSpec
    driver_path: Path | None = None
    expert_noise: float = 0.02

    def __post_init__(self) -> None:
        validate_name(self.name, "run name")
        if self.name.startswith("."):
            raise ConfigError(f"run name '{self.name}' would be a hidden file ({self.name}.mcap)")
        if len(self.name.encode()) > MAX_NAME_BYTES:
            raise ConfigError(
                f"run name of {len(self.name.encode())} bytes is too long: its log "
                f"'<name>.mcap' must fit a file name (at most {MAX_NAME_BYTES} bytes)"
            )
        if self.role not in ROLES:
            raise ConfigError(
                f"run '{self.name}': role must be one of {', '.join(ROLES)}, got '{self.role}'"
            )
        if not self.benchmark:
            raise ConfigError(f"run '{self.name}': benchmark must not be empty")
        if self.expert_noise < 0:
            raise ConfigError(
                f"run '{self.name}': expert_noise must be >= 0, got {self.expert_noise}"
            )
        if self.driver != EXPERT and self.driver_path is None:
            object.__setattr__(self, "driver_path", Path(self.driver))

    @property
    def is_expert(self) -> bool:
        return self.driver == EXPERT


_EPISODE_KEYS = {f.name for f in fields(EpisodeSpec)}
_PRODUCT_KEYS = ("driver", "track", "condition", "seed", "direction", "speed", "start_s")
_PRODUCT_DEFAULTS = {
    "driver": EXPERT,
    "track": "lake",
    "condition": "nominal",
    "seed": 0,
    "direction": "normal",
    "speed": EpisodeSpec.speed,
    "start_s": EpisodeSpec.start_s,
}
_RUN_KEYS = {"name", "benchmark", "role", "driver", "expert_noise"}
CAMPAIGN_KEYS = frozenset(_EPISODE_KEYS | _RUN_KEYS)  # what a campaign file may set
_PLACEHOLDERS = (
    "driver", "track", "condition", "condition_name", "seed", "direction", "speed", "start_s",
    "benchmark", "role",
)  # fmt: skip


def _resolve_driver(ref: str, base: Path, cwd: Path, where: str) -> Path | None:
    if ref == EXPERT:
        return None
    shipped = shipped_model(ref)  # sample:NAME, or a sample_logs/... path of a shipped model
    if shipped is not None:
        return shipped.resolve()
    path = Path(ref).expanduser()
    # the campaign's folder, then the working one: the same folder when run from there
    candidates = list(dict.fromkeys([path] if path.is_absolute() else [base / path, cwd / path]))
    for candidate in candidates:
        if link_loop(candidate) is not None:
            raise ConfigError(f"{where}: driver '{ref}': {no_such(candidate, 'model')}")
        if candidate.exists() or candidate.with_suffix(".safetensors").exists():
            return candidate.resolve()
    looked = ", ".join(str(c) for c in candidates)
    raise ConfigError(
        f"{where}: driver '{ref}' is neither 'expert' nor an existing model path "
        f"(looked at {looked})"
    )


def _check_keys(table: dict[str, Any], where: str, what: str, extra: str = "") -> None:
    unknown = sorted(set(table) - CAMPAIGN_KEYS)
    if unknown:
        allowed = extra + ", ".join(sorted(CAMPAIGN_KEYS))
        raise ConfigError(f"{where}: unknown {what} {', '.join(unknown)}; allowed: {allowed}")


def _axes(merged: dict[str, Any], where: str) -> list[list[Any]]:
    """The values of each product key (a scalar is a list of one)."""
    axes = []
    for key in _PRODUCT_KEYS:
        value = merged.get(key, _PRODUCT_DEFAULTS[key])
        values = value if isinstance(value, list) else [value]
        if not values:
            raise ConfigError(f"{where}: '{key}' is an empty list")
        axes.append(values)
    return axes


def _number(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: {key} must be a number, got {value!r}")
    return float(value)


def _run_name(template: Any, where: str, **values: Any) -> str:
    if not isinstance(template, str):
        raise ConfigError(f"{where}: name must be a text template, got {template!r}")
    if not template.strip():
        raise ConfigError(f"{where}: the name template is empty; give each run a name")
    try:
        # only the placeholders themselves: '{seed.__class__}' would name runs after internals
        fields_used = [f for _, f, _, _ in string.Formatter().parse(template) if f is not None]
        unknown = [f for f in fields_used if f not in _PLACEHOLDERS]
        if unknown:
            raise KeyError(unknown[0])
        return to_name(template.format(**values))
    except (KeyError, IndexError, ValueError) as error:
        raise ConfigError(
            f"{where}: bad name template '{template}' ({error}); "
            f"placeholders: {', '.join(_PLACEHOLDERS)}"
        ) from None


def _group_runs(merged: dict[str, Any], base: Path, cwd: Path, where: str) -> Iterator[RunSpec]:
    """The runs of one ``[[runs]]`` table (merged with the top-level defaults), in product order."""
    template = merged.get("name", DEFAULT_NAME)
    episode_kw = {k: merged[k] for k in _EPISODE_KEYS if k in merged and k not in _PRODUCT_KEYS}
    axes = _axes(merged, where)
    for driver, track, condition, seed, direction, speed, start_s in itertools.product(*axes):
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ConfigError(f"{where}: seed must be an integer, got {seed!r}")
        try:
            episode = EpisodeSpec(
                track=str(track),
                condition=str(condition),
                seed=seed,
                direction=str(direction),
                speed=_number(speed, "speed", where),
                start_s=_number(start_s, "start_s", where),
                **episode_kw,
            )
        except (TypeError, ConfigError) as error:
            raise ConfigError(f"{where}: {error}") from None
        driver = str(driver)
        driver_path = _resolve_driver(driver, base, cwd, where)
        benchmark = str(merged.get("benchmark", "workbench"))
        role = str(merged["role"]) if "role" in merged else default_role(condition=str(condition))
        label = EXPERT if driver_path is None else driver_path.with_suffix("").name
        name = _run_name(
            template, where, driver=label, track=track, condition=condition,
            condition_name=episode.parsed_condition.name, seed=seed, direction=direction,
            speed=f"{float(speed):g}", start_s=f"{float(start_s):g}", benchmark=benchmark,
            role=role,
        )  # fmt: skip
        noise = _number(merged.get("expert_noise", 0.02), "expert_noise", where)
        try:
            run = RunSpec(
                name, benchmark, role, driver, episode, driver_path=driver_path, expert_noise=noise
            )
        except ConfigError as error:
            raise ConfigError(f"{where}: {error}") from None
        yield run


def parse_campaign(
    data: dict[str, Any],
    base: Path,
    *,
    where: str = "campaign",
    cwd: Path | None = None,
    name_groups: bool = True,
    driver: str | None = None,
) -> list[RunSpec]:
    """Expand a parsed campaign (the TOML as a dict) into runs, in file order.

    A run without a role is ``nominal`` in the nominal condition and ``anomalous`` in any other
    (:func:`workbench.contract.default_role`).

    Args:
        data: top-level defaults and a ``runs`` list of groups.
        base: folder that relative driver paths are resolved against first (the file's).
        where: name of the source in error messages.
        cwd: second folder for relative driver paths (default: the current directory).
        name_groups: say which ``[[runs]]`` table an error is in (off for the one-run CLI).
        driver: replaces the top-level ``driver``: it drives every run whose ``[[runs]]`` table
            names no driver of its own (a campaign recorded with another system under test).

    Raises:
        ConfigError: unknown keys, bad values, missing models, duplicate run names.
    """
    cwd = cwd or Path.cwd()
    groups = data.get("runs")
    defaults = {k: v for k, v in data.items() if k != "runs"}
    _check_keys(defaults, where, "top-level key(s)", extra="runs, ")
    if driver is not None:
        defaults["driver"] = driver
    if not isinstance(groups, list) or not groups:
        raise ConfigError(f"{where}: expected at least one [[runs]] table")
    runs: list[RunSpec] = []
    seen: dict[str, str] = {}
    for g, group in enumerate(groups):
        gwhere = f"{where}: [[runs]] #{g + 1}" if name_groups else where
        if not isinstance(group, dict):
            raise ConfigError(f"{gwhere}: expected a table")
        _check_keys(group, gwhere, "key(s)")
        for run in _group_runs({**defaults, **group}, base, cwd, gwhere):
            if run.name in seen:
                raise ConfigError(
                    f"{gwhere}: run name '{run.name}' is also produced by {seen[run.name]}; "
                    "make the name template tell the runs apart"
                )
            seen[run.name] = gwhere
            runs.append(run)
    return runs


def load_campaign(path: Path, driver: str | None = None) -> list[RunSpec]:
    """Read and expand a campaign TOML file (format: ``campaigns/README.md``); ``driver``
    replaces its top-level driver (see :func:`parse_campaign`)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(no_such(path, "campaign file")) from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, expected a campaign TOML file") from None
    except OSError as error:  # a symbolic link loop, an unreadable file
        if link_loop(path) is not None:
            raise ConfigError(no_such(path, "campaign file")) from None
        raise ConfigError(f"{path}: cannot read the campaign file ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{path}: not a UTF-8 text file ({error.reason} at byte "
            f"{error.start}); expected a campaign TOML file"
        ) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from None
    return parse_campaign(data, path.resolve().parent, where=str(path), driver=driver)
