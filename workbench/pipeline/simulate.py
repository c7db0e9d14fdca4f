"""``simulate``: record closed-loop runs of the built-in simulator as simulation logs.

One run (:func:`simulate`) or a campaign of many (:func:`simulate_campaign`; the runs come from
:func:`workbench.sim.campaign.load_campaign`). Campaigns are resumable: a run whose log
exists and carries the same spec hash is skipped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import LogFormatError
from workbench.io.atomic import guard_overwrite
from workbench.io.episode_log import McapRecorder
from workbench.io.log_checks import describe_log
from workbench.io.mcap_log import LogReader, LogWriter
from workbench.io.metadata import SimulationInfo
from workbench.progress import progress_bar
from workbench.sim.campaign import EXPERT, RunSpec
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
from workbench.threads import ONLINE_THREADS as DEFAULT_THREADS
from workbench.threads import check_threads, torch_threads

ORIGIN = "workbench-sim"
CHUNK_SIZE = 1 << 20  # fixed MCAP chunking: the same run gives the same bytes


@dataclass(frozen=True)
class RunResult:
    """What recording one run did: ``status`` is ``recorded``, ``replaced`` (a log with another
    spec, role or benchmark was there), ``repaired`` (an unreadable log was there: truncated,
    a damaged chunk, foreign), ``skipped`` (the same spec was already recorded) or ``driven``
    (driven without a log; ``out`` is None)."""

    name: str
    out: Path | None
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
    return _recorded(path)[1]


def _recorded(path: Path) -> tuple[str, str | None, tuple[str, str] | None]:
    """What is at a campaign run's log: ``("missing"|"unreadable"|"log", spec hash or None,
    (role, benchmark) or None)``; a log with a damaged chunk is unreadable."""
    if not path.exists():
        return "missing", None, None
    try:
        with LogReader(path) as reader:
            info = reader.simulation()
            reader.check_chunks()
    except LogFormatError:
        return "unreadable", None, None
    value = info.extra.get("spec_hash")
    return "log", value if isinstance(value, str) else None, (info.role, info.benchmark)


def recorded_as(path: Path, run: RunSpec) -> str:
    """``"missing"``, ``"unreadable"`` (truncated, foreign, a damaged chunk), ``"log"`` (a
    readable log of another spec, driver, role or benchmark) or ``"same"`` (``run`` as it
    is, already recorded there: a resume keeps it)."""
    there, spec_hash, labels = _recorded(path)
    name, sha = _PROCESS_DRIVERS.identity(run)
    same = spec_hash == _digest(run, name, sha) and labels == (run.role, run.benchmark)
    return "same" if there == "log" and same else there


def expected_frames(spec: EpisodeSpec) -> int:
    """Frames a run takes when driven at cruising speed without failures."""
    n = spec.n_frames()
    if n is not None:
        return n
    return max(1, int(math.ceil(spec.laps * make_track(spec.track).length / spec.speed * spec.fps)))


class _Ticks:
    """Turns the loop's completed fraction into whole frames for a progress bar's ``advance``."""

    def __init__(self, total: int, advance: Callable[[int], None] | None) -> None:
        self.total = total
        self.advance = advance
        self.done = 0

    def __call__(self, fraction: float) -> None:
        now = min(self.total, int(fraction * self.total))
        if self.advance is not None and now > self.done:
            self.advance(now - self.done)
        self.done = max(self.done, now)

    def complete(self) -> None:
        """Advance the bar to the end (a run that stopped early, e.g. at its frame cap)."""
        if self.advance is not None and self.done < self.total:
            self.advance(self.total - self.done)
        self.done = self.total


@contextmanager
def _progress(
    run: RunSpec, on_progress: Callable[[float], None] | None, quiet: bool
) -> Iterator[Callable[[float], None] | None]:
    """The loop's progress callback: ``on_progress``, a progress bar of the run, or none."""
    if on_progress is not None or quiet:
        yield on_progress
        return
    total = expected_frames(run.episode)
    with progress_bar(total, f"simulate {run.name}") as advance:
        ticks = _Ticks(total, advance)
        yield ticks
        ticks.complete()


def _driver_for(run: RunSpec, sim: Any, cache: _DriverCache) -> Driver:
    """The driver ``run.driver`` names: the expert on the run's (possibly reversed) track, or
    the trained model at ``run.driver_path``."""
    if run.is_expert:
        return ExpertDriver(
            sim.track, noise=run.expert_noise, vehicle=sim.vehicle, fps=run.episode.fps
        )
    assert run.driver_path is not None
    return cache.model(run.driver_path)


def guard_run_output(out: Path, *, force: bool) -> None:
    """Refuse to replace an existing file at ``out`` without ``force``, saying what it is (a
    scored log, a foreign file): one run's ``--out`` is named by hand, unlike a campaign's.

    Raises:
        ConfigError: ``out`` is a folder, or exists without ``force``.
    """
    guard_overwrite(out, [], force=force, describe=describe_log)


def simulate(
    run: RunSpec,
    out: Path | None,
    *,
    driver: Driver | None = None,
    monitors: Sequence[StepMonitor] = (),
    on_progress: Callable[[float], None] | None = None,
    quiet: bool = True,
    threads: int = DEFAULT_THREADS,
    _cache: _DriverCache | None = None,
) -> RunResult:
    """Record one run into ``out`` (an ``.mcap`` file, written atomically).

    Args:
        run: what to record.
        out: the log to write (replaced if it exists); None drives the run without recording
            it (status ``driven``; the expert then runs without rendering, ten times faster).
        driver: a driver to use instead of the one ``run.driver`` names (its name and sha256
            are recorded).
        monitors: step monitors plugged into the loop (online scoring, fail-safe); they get
            the run's :class:`~workbench.io.episode_log.McapRecorder` and log through it.
        on_progress: called with the completed fraction after each frame.
        quiet: no progress bar (when ``on_progress`` is None).
        threads: torch CPU threads of the model driver and the monitors (:func:`torch_threads`).
            A model-driven log is the same byte for byte only with the same thread count
            (and machine and library versions): torch's kernels split their sums by thread.
    """
    looks = out is not None or bool(monitors) or driver is not None or not run.is_expert
    sim = build_simulator(run.episode, render=looks)
    if driver is None:
        driver = _driver_for(run, sim, _cache or _DriverCache())
    started = time.perf_counter()
    with torch_threads(threads), _progress(run, on_progress, quiet) as tick:
        if out is None:
            episode = run_episode(
                run.episode, driver, monitors=monitors, simulator=sim, on_progress=tick
            )
            return RunResult(run.name, None, "driven", episode, time.perf_counter() - started)
        info = simulation_info(run, driver.name, driver.sha256)
        with LogWriter(out, info, chunk_size=CHUNK_SIZE) as log:
            recorder = McapRecorder(log, run.episode.jpeg_quality)
            episode = run_episode(
                run.episode,
                driver,
                recorder=recorder,
                monitors=monitors,
                simulator=sim,
                on_progress=tick,
            )
    return RunResult(run.name, out, "recorded", episode, time.perf_counter() - started)


# -- campaigns --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignResult:
    """The runs of a campaign and what happened to each."""

    out_dir: Path
    runs: tuple[RunResult, ...]
    seconds: float

    def count(self, status: str) -> int:
        return sum(1 for r in self.runs if r.status == status)


_PROCESS_DRIVERS = _DriverCache()  # models loaded once per process (per worker under Ray)


def campaign_log_path(out_dir: str | Path, name: str) -> Path:
    """Where a campaign keeps the log of run ``name``: ``out_dir/<name>.mcap``."""
    return Path(out_dir) / f"{name}.mcap"


def record_run(
    run: RunSpec,
    out: Path,
    status: str,
    threads: int = DEFAULT_THREADS,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """Record one campaign run (the unit of work of an executor).

    Args:
        run: the run.
        out: its log.
        status: what the result reports: ``recorded`` (no log was there), ``replaced`` (a log
            with another spec was) or ``repaired`` (an unreadable file was).
        threads: torch CPU threads of a model driver (:func:`torch_threads`).
        progress: ``advance(n_frames)`` as frames are recorded (the local executor's bar).
    """
    ticks = _Ticks(expected_frames(run.episode), progress)
    result = simulate(run, out, on_progress=ticks, threads=threads, _cache=_PROCESS_DRIVERS)
    ticks.complete()
    return RunResult(result.name, result.out, status, result.episode, result.seconds)


def simulate_campaign(
    runs: Sequence[RunSpec],
    out_dir: Path,
    *,
    quiet: bool = False,
    force: bool = False,
    executor: str = "local",
    address: str | None = None,
    threads: int = DEFAULT_THREADS,
) -> CampaignResult:
    """Record every run into ``out_dir/<name>.mcap``, skipping those already recorded with the
    same spec (unless ``force``). Each log is written atomically, so an interrupted campaign
    resumes where it stopped.

    Args:
        runs: the campaign's runs (:func:`workbench.sim.campaign.load_campaign`).
        out_dir: folder of the logs.
        quiet: no progress bar.
        force: record every run again.
        executor: ``local`` (in this process, one run after the other) or ``ray`` (one task per
            run; ``out_dir`` and the model paths must be reachable from every node).
        address: the Ray cluster (None: a local Ray instance).
        threads: torch CPU threads of each run's model driver (:func:`torch_threads`).
    """
    from workbench.distributed import make_executor

    check_threads(threads)
    pool = make_executor(executor, address)
    out_dir = Path(out_dir)
    started = time.perf_counter()
    results: dict[int, RunResult] = {}
    tasks: list[tuple[RunSpec, Path, str, int]] = []
    weights: list[int] = []
    order: list[int] = []
    for i, run in enumerate(runs):
        out = campaign_log_path(out_dir, run.name)
        there = recorded_as(out, run)
        if not force and there == "same":
            results[i] = RunResult(run.name, out, "skipped")
            continue
        there = "log" if there == "same" else there
        status = {"missing": "recorded", "unreadable": "repaired", "log": "replaced"}[there]
        tasks.append((run, out, status, threads))
        weights.append(expected_frames(run.episode))
        order.append(i)
    with progress_bar(
        sum(weights),
        f"campaign: {len(tasks)} of {len(runs)} runs to record ({pool.name})",
        quiet=quiet or not tasks,
    ) as advance:
        for i, result in zip(order, pool.map(record_run, tasks, weights, advance), strict=True):
            results[i] = result
    return CampaignResult(
        out_dir, tuple(results[i] for i in range(len(runs))), time.perf_counter() - started
    )
