"""``simulate``: record closed-loop runs of the built-in simulator as simulation logs.

One run (:func:`simulate`) or a campaign of many (:func:`simulate_campaign`, from a TOML file
read by :func:`load_campaign`; the format is documented in ``campaigns/README.md``). Campaigns
are resumable: a run whose log exists and carries the same spec hash is skipped.
"""

from __future__ import annotations

import itertools
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, LogFormatError
from workbench.io.mcap_log import LogReader, LogWriter
from workbench.io.metadata import ROLES, SimulationInfo
from workbench.names import to_name, validate_name
from workbench.progress import progress_bar
from workbench.resources import shipped_model
from workbench.sim.drivers import Driver, ExpertDriver
from workbench.sim.episode import (
    SIMULATOR_NAME,
    SIMULATOR_VERSION,
    EpisodeResult,
    EpisodeSpec,
    StepMonitor,
    build_simulator,
    run_episode,
)
from workbench.sim.track import make_track

EXPERT = "expert"
ORIGIN = "workbench-sim"
CHUNK_SIZE = 1 << 20  # fixed MCAP chunking: the same run gives the same bytes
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
        if self.role not in ROLES:
            raise ConfigError(f"run '{self.name}': role must be one of {', '.join(ROLES)}, got '{self.role}'")
        if not self.benchmark:
            raise ConfigError(f"run '{self.name}': benchmark must not be empty")
        if self.expert_noise < 0:
            raise ConfigError(f"run '{self.name}': expert_noise must be >= 0, got {self.expert_noise}")
        if self.driver != EXPERT and self.driver_path is None:
            object.__setattr__(self, "driver_path", Path(self.driver))

    @property
    def is_expert(self) -> bool:
        return self.driver == EXPERT


@dataclass(frozen=True)
class RunResult:
    """What recording one run did: ``status`` is ``recorded``, ``replaced`` (a log with another
    spec was there) or ``skipped`` (the same spec was already recorded)."""

    name: str
    out: Path
    status: str
    episode: EpisodeResult | None = None
    seconds: float = 0.0

    @property
    def fps(self) -> float:
        """Frames recorded per second of wall time."""
        return self.episode.frames / self.seconds if self.episode and self.seconds > 0 else 0.0


@dataclass
class _DriverCache:
    """Loads each model once (per process) and knows its identity without loading it.

    Models are keyed by path *and* checkpoint hash, so a model retrained in place is loaded
    again; hashing a checkpoint takes milliseconds, loading it much longer.
    """

    loaded: dict[tuple[Path, str], Driver] = field(default_factory=dict)

    def identity(self, run: RunSpec) -> tuple[str, str]:
        """(name, sha256) that the log records for the run's driver."""
        if run.is_expert:
            return EXPERT, ""
        path = run.driver_path
        assert path is not None
        from workbench.models.driving import driver_sha256

        name = path.name if path.is_dir() else path.with_suffix("").name
        return name, driver_sha256(path)

    def model(self, path: Path) -> Driver:
        from workbench.models.driving import driver_sha256, load_driver

        key = (path, driver_sha256(path))
        if key not in self.loaded:
            self.loaded[key] = load_driver(path)
        return self.loaded[key]


def _digest(run: RunSpec, driver_name: str, driver_sha: str) -> str:
    label = f"{driver_name}:noise={run.expert_noise:g}" if run.is_expert else driver_name
    return run.episode.digest(label, driver_sha)


def simulation_info(run: RunSpec, driver_name: str, driver_sha: str) -> SimulationInfo:
    """The ``simulation`` metadata record of a run (its spec and spec hash in ``extra``)."""
    spec = run.episode
    return SimulationInfo(
        name=run.name,
        benchmark=run.benchmark,
        role=run.role,
        origin=ORIGIN,
        simulator=SIMULATOR_NAME,
        track=spec.track,
        condition=spec.condition,
        driving_model=driver_name,
        driving_model_sha256=driver_sha,
        seed=spec.seed,
        fps=spec.fps,
        extra={
            "spec": spec.to_dict(),
            "spec_hash": _digest(run, driver_name, driver_sha),
            # the off-track limit of |cte|, for viewers and reports of the log alone
            "road_half_width_m": make_track(spec.track).half_width,
            "simulator_version": SIMULATOR_VERSION,
            "driver": run.driver,
            "expert_noise": run.expert_noise if run.is_expert else None,
        },
    )


def recorded_spec_hash(path: Path) -> str | None:
    """The spec hash a recorded log carries, or None when the file is missing, unreadable or
    was not written by ``simulate``."""
    if not path.is_file():
        return None
    try:
        with LogReader(path) as reader:
            value = reader.simulation().extra.get("spec_hash")
    except LogFormatError:
        return None
    return value if isinstance(value, str) else None


def expected_frames(spec: EpisodeSpec) -> int:
    """Frames a run takes when driven at cruising speed without failures."""
    n = spec.n_frames()
    if n is not None:
        return n
    return max(1, int(math.ceil(spec.laps * make_track(spec.track).length / spec.speed * spec.fps)))


def simulate(
    run: RunSpec,
    out: Path,
    *,
    driver: Driver | None = None,
    monitors: Sequence[StepMonitor] = (),
    on_progress: Callable[[float], None] | None = None,
    quiet: bool = True,
    _cache: _DriverCache | None = None,
) -> RunResult:
    """Record one run into ``out`` (an ``.mcap`` file, written atomically).

    Args:
        run: what to record.
        out: the log to write (replaced if it exists).
        driver: a driver to use instead of the one ``run.driver`` names (its name and sha256
            are recorded).
        monitors: step monitors plugged into the loop (online scoring, fail-safe).
        on_progress: called with the completed fraction after each frame.
        quiet: no progress bar (when ``on_progress`` is None).
    """
    cache = _cache or _DriverCache()
    sim = build_simulator(run.episode, render=True)
    if driver is None:
        if run.is_expert:
            driver = ExpertDriver(sim.track, noise=run.expert_noise, vehicle=sim.vehicle, fps=run.episode.fps)
        else:
            assert run.driver_path is not None
            driver = cache.model(run.driver_path)
    info = simulation_info(run, driver.name, driver.sha256)
    started = time.perf_counter()
    if on_progress is None and not quiet:
        total = expected_frames(run.episode)
        with progress_bar(total, f"simulate {run.name}") as advance:
            state = {"done": 0}

            def tick(fraction: float) -> None:
                now = min(total, int(fraction * total))
                if now > state["done"]:
                    advance(now - state["done"])
                    state["done"] = now

            with LogWriter(out, info, chunk_size=CHUNK_SIZE) as log:
                episode = run_episode(run.episode, driver, log=log, monitors=monitors, simulator=sim, on_progress=tick)
            advance(max(0, total - state["done"]))
    else:
        with LogWriter(out, info, chunk_size=CHUNK_SIZE) as log:
            episode = run_episode(run.episode, driver, log=log, monitors=monitors, simulator=sim, on_progress=on_progress)
    return RunResult(run.name, out, "recorded", episode, time.perf_counter() - started)


# -- campaigns --------------------------------------------------------------------------------

_EPISODE_KEYS = {f.name for f in fields(EpisodeSpec)}
_PRODUCT_KEYS = ("driver", "track", "condition", "seed", "direction")
_RUN_KEYS = {"name", "benchmark", "role", "driver", "expert_noise"}
_ALLOWED = _EPISODE_KEYS | _RUN_KEYS


def _resolve_driver(ref: str, base: Path, cwd: Path, where: str) -> Path | None:
    if ref == EXPERT:
        return None
    shipped = shipped_model(ref)  # sample:NAME, or a sample_logs/... path of a shipped model
    if shipped is not None:
        return shipped.resolve()
    path = Path(ref).expanduser()
    candidates = [path] if path.is_absolute() else [base / path, cwd / path]
    for candidate in candidates:
        if candidate.exists() or candidate.with_suffix(".safetensors").exists():
            return candidate.resolve()
    looked = ", ".join(str(c) for c in candidates)
    raise ConfigError(f"{where}: driver '{ref}' is neither 'expert' nor an existing model path (looked at {looked})")


def parse_campaign(
    data: dict[str, Any], base: Path, *, where: str = "campaign", cwd: Path | None = None, name_groups: bool = True
) -> list[RunSpec]:
    """Expand a parsed campaign (the TOML as a dict) into runs, in file order.

    Args:
        data: top-level defaults and a ``runs`` list of groups.
        base: folder that relative driver paths are resolved against first (the file's).
        where: name of the source in error messages.
        cwd: second folder for relative driver paths (default: the current directory).
        name_groups: say which ``[[runs]]`` table an error is in (off for the one-run CLI).

    Raises:
        ConfigError: unknown keys, bad values, missing models, duplicate run names.
    """
    cwd = cwd or Path.cwd()
    groups = data.get("runs")
    defaults = {k: v for k, v in data.items() if k != "runs"}
    unknown = sorted(set(defaults) - _ALLOWED)
    if unknown:
        raise ConfigError(f"{where}: unknown top-level key(s) {', '.join(unknown)}; allowed: runs, {', '.join(sorted(_ALLOWED))}")
    if not isinstance(groups, list) or not groups:
        raise ConfigError(f"{where}: expected at least one [[runs]] table")
    runs: list[RunSpec] = []
    seen: dict[str, str] = {}
    for g, group in enumerate(groups):
        gwhere = f"{where}: [[runs]] #{g + 1}" if name_groups else where
        if not isinstance(group, dict):
            raise ConfigError(f"{gwhere}: expected a table")
        unknown = sorted(set(group) - _ALLOWED)
        if unknown:
            raise ConfigError(f"{gwhere}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_ALLOWED))}")
        merged = {**defaults, **group}
        axes = []
        for key in _PRODUCT_KEYS:
            value = merged.get(key, {"driver": EXPERT, "track": "lake", "condition": "nominal", "seed": 0, "direction": "normal"}[key])
            values = value if isinstance(value, list) else [value]
            if not values:
                raise ConfigError(f"{gwhere}: '{key}' is an empty list")
            axes.append(values)
        template = merged.get("name", DEFAULT_NAME)
        for driver, track, condition, seed, direction in itertools.product(*axes):
            if not isinstance(seed, int) or isinstance(seed, bool):
                raise ConfigError(f"{gwhere}: seed must be an integer, got {seed!r}")
            episode_kw = {k: merged[k] for k in _EPISODE_KEYS if k in merged and k not in _PRODUCT_KEYS}
            try:
                episode = EpisodeSpec(track=str(track), condition=str(condition), seed=seed, direction=str(direction), **episode_kw)
            except TypeError as error:
                raise ConfigError(f"{gwhere}: {error}") from None
            except ConfigError as error:
                raise ConfigError(f"{gwhere}: {error}") from None
            driver = str(driver)
            driver_path = _resolve_driver(driver, base, cwd, gwhere)
            driver_label = EXPERT if driver_path is None else driver_path.with_suffix("").name
            benchmark = str(merged.get("benchmark", "workbench"))
            role = str(merged.get("role", "nominal"))
            try:
                name = template.format(
                    driver=driver_label, track=track, condition=condition, seed=seed,
                    direction=direction, benchmark=benchmark, role=role,
                )
            except (KeyError, IndexError, ValueError) as error:
                raise ConfigError(f"{gwhere}: bad name template '{template}' ({error}); placeholders: {', '.join(('driver', 'track', 'condition', 'seed', 'direction', 'benchmark', 'role'))}") from None
            name = to_name(name)
            if name in seen:
                raise ConfigError(f"{gwhere}: run name '{name}' is also produced by {seen[name]}; make the name template tell the runs apart")
            seen[name] = gwhere
            try:
                runs.append(
                    RunSpec(name, benchmark, role, driver, episode, driver_path=driver_path, expert_noise=float(merged.get("expert_noise", 0.02)))
                )
            except ConfigError as error:
                raise ConfigError(f"{gwhere}: {error}") from None
    return runs


def load_campaign(path: Path) -> list[RunSpec]:
    """Read and expand a campaign TOML file (format: ``campaigns/README.md``)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such campaign file") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from None
    return parse_campaign(data, path.resolve().parent, where=str(path))


@dataclass(frozen=True)
class CampaignResult:
    """The runs of a campaign and what happened to each."""

    out_dir: Path
    runs: tuple[RunResult, ...]
    seconds: float

    def count(self, status: str) -> int:
        return sum(1 for r in self.runs if r.status == status)


_PROCESS_DRIVERS = _DriverCache()  # models loaded once per process (per worker under Ray)


def record_run(run: RunSpec, out: Path, replaced: bool, progress: Callable[[int], None] | None = None) -> RunResult:
    """Record one campaign run (the unit of work of an executor).

    Args:
        run: the run.
        out: its log.
        replaced: a log with another spec was there (reported as ``replaced``).
        progress: ``advance(n_frames)`` as frames are recorded (the local executor's bar).
    """
    total = expected_frames(run.episode)
    state = {"done": 0}

    def tick(fraction: float) -> None:
        now = min(total, int(fraction * total))
        if progress is not None and now > state["done"]:
            progress(now - state["done"])
        state["done"] = max(state["done"], now)

    result = simulate(run, out, on_progress=tick, _cache=_PROCESS_DRIVERS)
    if progress is not None and state["done"] < total:
        progress(total - state["done"])
    if replaced:
        result = RunResult(result.name, result.out, "replaced", result.episode, result.seconds)
    return result


def simulate_campaign(
    runs: Sequence[RunSpec],
    out_dir: Path,
    *,
    quiet: bool = False,
    force: bool = False,
    executor: str = "local",
    address: str | None = None,
) -> CampaignResult:
    """Record every run into ``out_dir/<name>.mcap``, skipping those already recorded with the
    same spec (unless ``force``). Each log is written atomically, so an interrupted campaign
    resumes where it stopped.

    Args:
        runs: the campaign's runs (:func:`load_campaign`).
        out_dir: folder of the logs.
        quiet: no progress bar.
        force: record every run again.
        executor: ``local`` (in this process, one run after the other) or ``ray`` (one task per
            run; ``out_dir`` and the model paths must be reachable from every node).
        address: the Ray cluster (None: a local Ray instance).
    """
    from workbench.distributed import make_executor

    pool = make_executor(executor, address)
    out_dir = Path(out_dir)
    started = time.perf_counter()
    results: dict[int, RunResult] = {}
    tasks: list[tuple[RunSpec, Path, bool]] = []
    weights: list[int] = []
    order: list[int] = []
    for i, run in enumerate(runs):
        out = out_dir / f"{run.name}.mcap"
        name, sha = _PROCESS_DRIVERS.identity(run)
        was_there = out.exists()
        if not force and was_there and recorded_spec_hash(out) == _digest(run, name, sha):
            results[i] = RunResult(run.name, out, "skipped")
            continue
        tasks.append((run, out, was_there))
        weights.append(expected_frames(run.episode))
        order.append(i)
    with progress_bar(sum(weights), f"campaign: {len(tasks)} of {len(runs)} runs to record ({pool.name})", quiet=quiet or not tasks) as advance:
        for i, result in zip(order, pool.map(record_run, tasks, weights, advance), strict=True):
            results[i] = result
    return CampaignResult(out_dir, tuple(results[i] for i in range(len(runs))), time.perf_counter() - started)
