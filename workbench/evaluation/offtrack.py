"""Off-track series rebuilt from failure onsets, for score traces published without them.

The ICST 2024 replication package publishes the onset of every failure and, per (simulation,
TTF), which failures its evaluation found undetectable, but not the off-track series. Which
failures are undetectable depends on the off-track series and the onsets alone (the faithful
rule, :func:`~workbench.evaluation.protocols.icst2024.faithful_detection_windows`), never on a
scoring model; so the published undetectable sets are observations of the unknown series, and
the same series serves every model of a simulation and both protocols.

Each failure's off-track run starts at its onset and lasts a number of frames, cut one frame
before the next onset so that every onset stays a false-to-true edge. :func:`rebuild_runs`
chooses those lengths:

- ``published``: for a simulation with published undetectable sets, start from the run length
  fitted to its benchmark and change single runs where that is needed to reproduce the sets
  (:func:`runs_matching`); any other simulation gets the length fitted to the published sets of
  the *other* simulations of its benchmark (leave one out);
- ``fitted``: every simulation gets the leave-one-out length, its own sets unused (how well the
  rule predicts simulations it has not seen);
- ``fixed``: one length for every run.

A fitted length is the shortest with the fewest disagreements (failure x TTF) between the rule
and the published sets; the candidates run from one frame to twice the longest TTF.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from workbench.errors import ConfigError, LogFormatError

MODES = ("published", "fitted", "fixed")
# (simulation, ttf) -> onsets published as undetectable
UndetectableSets = Mapping[tuple[str, float], frozenset[int]]


def off_track_series(
    n_frames: int, onsets: Sequence[int], runs: int | Sequence[int] | np.ndarray
) -> np.ndarray:
    """An off-track series: ``runs`` frames from each onset (one length, or one per onset in
    sorted order), cut one frame before the next onset and at the end of the simulation.

    Returns:
        ``(n_frames,)`` bool.

    Raises:
        LogFormatError: an onset outside ``[1, n_frames)``.
    """
    off = np.zeros(n_frames, dtype=bool)
    starts = np.asarray(sorted(set(onsets)), dtype=np.int64)
    for onset in starts:
        if not 1 <= onset < n_frames:
            raise LogFormatError(
                f"failure onset {onset} outside the simulation's frames [1, {n_frames})"
            )
    if starts.size == 0:
        return off
    lengths = np.broadcast_to(np.asarray(runs, dtype=np.int64), starts.shape)
    limits = np.append(starts[1:] - 1, n_frames)
    ends = np.minimum(starts + np.maximum(lengths, 1), limits)
    delta = np.zeros(n_frames + 1, dtype=np.int64)
    np.add.at(delta, starts, 1)
    np.add.at(delta, ends, -1)
    return np.cumsum(delta[:-1]) > 0


def faithful_undetectable(
    onsets: np.ndarray, runs: int | Sequence[int] | np.ndarray, fps: int, ttfs: Sequence[float]
) -> np.ndarray:
    """``(len(ttfs), k)`` bool: which failures the faithful rule finds undetectable at each
    TTF when the off-track runs have the given lengths (``onsets`` sorted and distinct)."""
    per_failure = np.broadcast_to(np.asarray(runs, dtype=np.int64), onsets.shape)
    return undetectable_many(onsets, per_failure[None, :], fps, ttfs)[0]


def undetectable_many(
    onsets: np.ndarray, runs: np.ndarray, fps: int, ttfs: Sequence[float]
) -> np.ndarray:
    """:func:`faithful_undetectable` for ``m`` choices of run lengths at once: ``runs`` is
    ``(m, k)``, the result ``(m, len(ttfs), k)`` bool.

    The rule of :func:`~workbench.evaluation.protocols.icst2024.faithful_detection_windows`
    (its sequential reference), each step done for every row of ``runs`` together: the rows are
    the candidates a fit compares, so one pass over the failures decides all of them.

    Raises:
        LogFormatError: an onset before frame 1.
    """
    m, k = runs.shape
    out = np.zeros((m, len(ttfs), k), dtype=bool)
    if k == 0:
        return out
    if onsets[0] < 1:
        raise LogFormatError(f"failure onset {onsets[0]} outside the simulation's frames [1, ...)")
    n = int(onsets[-1]) + 1
    # off_track_series for every row: each run from its onset, cut before the next onset
    limits = np.append(onsets[1:] - 1, n)
    ends = np.minimum(onsets + np.maximum(runs, 1), limits)
    off = np.zeros((m, n), dtype=np.int8)
    for i, (start, longest) in enumerate(
        zip(onsets.tolist(), ends.max(axis=0).tolist(), strict=True)
    ):
        off[:, start:longest] = np.arange(start, longest)[None, :] < ends[:, i : i + 1]
    for t, ttf in enumerate(ttfs):
        a, b = int(int(fps) * ttf), int(int(fps) * (ttf - 1))
        work = off.copy()
        for j, f in enumerate(onsets.tolist()):
            if f - a < 0:
                out[:, t, j] = True
                continue
            window = work[:, f - a : f - b + 1]  # a view: accepted windows are written through
            blocked = window.sum(axis=1) > 2
            out[:, t, j] = blocked
            window[~blocked] = 1
    return out


def published_undetectable(published: pl.DataFrame) -> dict[tuple[str, float], frozenset[int]]:
    """Per (simulation, ttf) of published results: the onsets most of its tables (models x
    confidence levels) publish as undetectable; a tie counts as detectable.

    Args:
        published: ``workbench.io.icst2024_published.read_published_results``.
    """
    if published.height == 0:
        return {}
    keys = ["simulation", "ttf"]
    tables = published.group_by(keys).agg(pl.len().alias("tables"))
    majority = (
        published.select(*keys, pl.col("undetectable_ids").alias("onset"))
        .explode("onset")
        .drop_nulls("onset")
        .group_by(*keys, "onset")
        .agg(pl.len().alias("votes"))
        .join(tables, on=keys)
        .filter(2 * pl.col("votes") > pl.col("tables"))
    )
    sets: dict[tuple[str, float], set[int]] = {k: set() for k in tables.select(keys).iter_rows()}
    for name, ttf, onset in majority.select(*keys, "onset").iter_rows():
        sets[(name, ttf)].add(int(onset))
    return {k: frozenset(v) for k, v in sets.items()}


@dataclass(frozen=True)
class PublishedSets:
    """The published undetectable sets of one simulation.

    Attributes:
        onsets: ``(k,)`` its failure onsets, sorted and distinct.
        ttfs: the times to failure published.
        undetectable: ``(len(ttfs), k)`` bool, published as undetectable.
    """

    onsets: np.ndarray
    ttfs: tuple[float, ...]
    undetectable: np.ndarray

    @classmethod
    def of(cls, name: str, onsets: np.ndarray, sets: UndetectableSets) -> PublishedSets:
        ttfs = tuple(sorted(t for (n, t) in sets if n == name))
        marks = np.array([np.isin(onsets, list(sets[(name, t)])) for t in ttfs], dtype=bool)
        return cls(onsets, ttfs, marks.reshape(len(ttfs), onsets.size))

    def disagreements(
        self, runs: int | Sequence[int] | np.ndarray, fps: int, upto: int | None = None
    ) -> np.ndarray:
        """``(k,)`` int (the first ``upto`` failures): per failure, at how many TTFs the
        faithful rule with these runs and the published sets disagree on its undetectability."""
        per_failure = np.broadcast_to(np.asarray(runs, dtype=np.int64), self.onsets.shape)
        return self.disagreements_many(per_failure[None, :], fps, upto)[0]

    def costs(self, lengths: np.ndarray, fps: int) -> np.ndarray:
        """Total disagreements with each constant run length (lengths that decide alike are
        computed once)."""
        gaps = np.maximum(np.append(np.diff(self.onsets) - 1, np.iinfo(np.int64).max), 1)
        runs = np.minimum(np.asarray(lengths, dtype=np.int64)[:, None], gaps[None, :])
        # a run that reaches no detection window of a later failure decides as one frame does
        reach = int(fps * max(self.ttfs, default=1.0))
        window_starts = np.append(self.onsets[1:] - reach, np.iinfo(np.int64).max)
        relevant = np.where(self.onsets + runs > window_starts, runs, 1)
        unique, inverse = np.unique(relevant, axis=0, return_inverse=True)
        return self.disagreements_many(unique, fps).sum(axis=1)[inverse.ravel()]

    def disagreements_many(self, runs: np.ndarray, fps: int, upto: int | None = None) -> np.ndarray:
        """:meth:`disagreements` for each row of ``runs`` (``(m, k)``): ``(m, k)`` int (the
        first ``upto`` failures)."""
        k = self.onsets.size if upto is None else upto
        mine = undetectable_many(self.onsets[:k], runs[:, :k], fps, self.ttfs)
        return (mine != self.undetectable[None, :, :k]).sum(axis=1)


def clipped_runs(onsets: np.ndarray, length: int) -> np.ndarray:
    """``length`` for every run, each cut to the frames before the next onset."""
    gaps = np.append(np.diff(onsets) - 1, np.iinfo(np.int64).max)
    return np.minimum(np.full(onsets.size, length, dtype=np.int64), np.maximum(gaps, 1))


def runs_matching(published: PublishedSets, length: int, fps: int) -> np.ndarray:
    """Run lengths that reproduce the published undetectable sets of one simulation, as close
    to ``length`` as they allow.

    Failures are taken in order; when failure ``j`` disagrees with its published sets, the run
    of failure ``j - 1`` (the run that reaches the frames between the two onsets) gets the
    length with the fewest disagreements for ``j``, the nearest to ``length`` among those.
    Earlier failures never depend on that run, so each change keeps what came before. Where
    onsets lie closer together than a detection window, an earlier run also reaches the windows
    of ``j``: when no length of run ``j - 1`` removes the disagreement, the earlier run whose
    change leaves the fewest disagreements among failures ``0..j`` (the nearest to ``length``)
    takes it, if that is fewer than before.
    """
    onsets = published.onsets
    runs = clipped_runs(onsets, length)
    reach = int(fps * max(published.ttfs, default=1.0)) + 1
    j = 1
    while j < onsets.size:
        wrong = np.flatnonzero(published.disagreements(runs, fps)[j:])
        if wrong.size == 0:
            break
        j += int(wrong[0])
        candidates = _run_candidates(onsets, j - 1, j, length, reach)
        missed = published.disagreements_many(_trials(runs, j - 1, candidates), fps, j + 1)[:, j]
        # fewest disagreements for j, then the nearest to length, then the shortest
        runs[j - 1] = candidates[np.lexsort((candidates, np.abs(candidates - length), missed))[0]]
        if missed.min() > 0:
            _change_an_earlier_run(published, runs, j, length, fps, reach)
        j += 1
    return runs


def _run_candidates(onsets: np.ndarray, i: int, j: int, length: int, reach: int) -> np.ndarray:
    """Lengths of run ``i`` that decide differently for failure ``j`` (shorter runs reach no
    window of ``j`` and are all alike; runs end before the next onset)."""
    gap = int(max(onsets[i + 1] - onsets[i] - 1, 1))
    near = np.arange(max(1, int(onsets[j] - onsets[i]) - reach), gap + 1)
    return np.unique(np.concatenate([[1, min(length, gap)], near]))


def _trials(runs: np.ndarray, i: int, candidates: np.ndarray) -> np.ndarray:
    """``runs`` once per candidate length of run ``i``."""
    trials = np.repeat(runs[None, :], candidates.size, axis=0)
    trials[:, i] = candidates
    return trials


def _change_an_earlier_run(
    published: PublishedSets, runs: np.ndarray, j: int, length: int, fps: int, reach: int
) -> None:
    """Give the run before ``j - 1`` that best removes the disagreement of ``j`` its length
    (in place), when one lowers the disagreements among failures ``0..j``."""
    onsets = published.onsets
    best = (int(published.disagreements(runs, fps, upto=j + 1).sum()), 0, 0)
    choice = None
    for i in range(j - 2, -1, -1):
        if onsets[i + 1] - 1 < onsets[j] - reach:
            break  # this run and every earlier one end before the windows of j
        candidates = _run_candidates(onsets, i, j, length, reach)
        totals = published.disagreements_many(_trials(runs, i, candidates), fps, j + 1).sum(1)
        for total, candidate in zip(totals.tolist(), candidates.tolist(), strict=True):
            key = (total, abs(candidate - length), candidate)
            if key < best:
                best, choice = key, (i, candidate)
    if choice is not None:
        runs[choice[0]] = choice[1]


@dataclass
class RebuiltRuns:
    """Run lengths per simulation and how each was chosen.

    Attributes:
        runs: simulation -> run length (frames) of each onset, in sorted onset order.
        fitted: benchmark -> the length fitted to every published simulation of it.
        simulations: simulation -> how its runs were chosen (written into ``run.json``).
    """

    runs: dict[str, np.ndarray]
    fitted: dict[str, int] = field(default_factory=dict)
    simulations: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_dict(self, mode: str, fps: int) -> dict[str, Any]:
        """JSON-able form (``run.json``'s ``off_track``)."""
        return {
            "mode": mode,
            "fps": fps,
            "fitted_run_frames": self.fitted,
            "simulations": self.simulations,
        }


def _candidate_lengths(fps: int, sets: UndetectableSets) -> np.ndarray:
    """One frame up to twice the longest TTF published."""
    longest = max((t for _, t in sets), default=1.0)
    return np.arange(1, int(2 * fps * longest) + 1)


def _fit(total: np.ndarray, lengths: np.ndarray) -> int:
    """The shortest length with the fewest disagreements."""
    return int(lengths[int(np.argmin(total))])


def rebuild_runs(
    onsets: Mapping[str, Sequence[int]],
    benchmarks: Mapping[str, str],
    sets: UndetectableSets,
    *,
    fps: int,
    mode: str = "published",
    fixed_frames: int = 1,
) -> RebuiltRuns:
    """Run lengths of every simulation of ``onsets`` (see the module docstring).

    Args:
        onsets: simulation -> failure onsets (frames).
        benchmarks: simulation -> benchmark.
        sets: :func:`published_undetectable` (may be empty).
        fps: the frame rate of the published results.
        mode: ``published``, ``fitted`` or ``fixed``.
        fixed_frames: the length of every run in mode ``fixed``.

    Raises:
        ConfigError: an unknown mode.
    """
    if mode not in MODES:
        raise ConfigError(f"off-track mode must be one of {', '.join(MODES)}, got '{mode}'")
    ordered = {n: np.asarray(sorted(set(v)), dtype=np.int64) for n, v in onsets.items()}
    if mode == "fixed":
        return RebuiltRuns(
            {n: clipped_runs(o, fixed_frames) for n, o in ordered.items()},
            simulations={n: {"source": "fixed", "run_frames": fixed_frames} for n in ordered},
        )
    names = {n for n, _ in sets}
    held = {n: PublishedSets.of(n, o, sets) for n, o in ordered.items() if n in names}
    lengths = _candidate_lengths(fps, sets)
    cost = {n: p.costs(lengths, fps) for n, p in held.items()}
    result = RebuiltRuns({})
    for benchmark in sorted({benchmarks[n] for n in ordered}):
        mine = [n for n in held if benchmarks[n] == benchmark]
        pool = mine or list(held)  # a benchmark without published sets learns from the others
        total = sum((cost[n] for n in pool), np.zeros(lengths.size, dtype=np.int64))
        if mine:
            result.fitted[benchmark] = _fit(total, lengths)
        for name in sorted(n for n in ordered if benchmarks[n] == benchmark):
            if mode == "published" and name in held:
                length = result.fitted[benchmark]
                runs = runs_matching(held[name], length, fps)
                result.runs[name] = runs
                result.simulations[name] = {
                    "source": "published",
                    "benchmark_run_frames": length,
                    "runs_changed": int((runs != clipped_runs(ordered[name], length)).sum()),
                    "unmatched": int(held[name].disagreements(runs, fps).sum()),
                }
                continue
            others = [n for n in pool if n != name]
            left_out = total - cost[name] if name in pool else total
            length = _fit(left_out, lengths) if others else 1
            result.runs[name] = clipped_runs(ordered[name], length)
            result.simulations[name] = {
                "source": "fitted",
                "run_frames": length,
                "fitted_on": len(others),
                "fitted_on_benchmark": benchmark if mine else "all",
            }
    return result
