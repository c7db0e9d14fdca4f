"""A log as one polars **frame table**: one row per camera frame, every scalar channel aligned.

Alignment rule: each scalar sample belongs to the camera frame with the same timestamp, or the
latest frame before it (samples before the first frame belong to none). When several samples
fall on one frame the last one wins; a frame that no sample falls on holds null.

Columns: ``frame`` (Int64, 0..n-1), ``t_ns`` (Int64, ns since the start of the run),
``steering``, ``throttle``, ``speed``, ``brake``, ``cte``, ``lateral_speed`` (Float64),
``off_track`` (Boolean), ``condition`` (String), ``condition_intensity`` (Float64), and for
every uncertainty channel
``score:<label>`` plus ``score:<label>:<field>`` for its other numeric fields. Channels a log
lacks are null columns (``cte`` of a Udacity log without one, say), so every table has the same
base schema.
"""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from workbench.errors import LogFormatError
from workbench.io import channels
from workbench.io.atomic import atomic_path, sha256_file
from workbench.io.mcap_log import LogReader
from workbench.io.metadata import SimulationInfo, scorer_records

BASE_SCHEMA: dict[str, Any] = {
    channels.FRAME: pl.Int64,
    channels.T_NS: pl.Int64,
    **{column: pl.Float64 for column in channels.SCALAR_COLUMNS.values()},
    **{column: pl.Boolean for column in channels.FLAG_COLUMNS.values()},
    channels.CONDITION_NAME: pl.String,
    channels.CONDITION_INTENSITY: pl.Float64,
}


@dataclass
class FrameTable:
    """One simulation as a polars frame table plus its metadata."""

    df: pl.DataFrame
    simulation: SimulationInfo
    scorers: dict[str, dict[str, Any]] = field(default_factory=dict)  # label -> scorer record
    path: Path | None = None
    topics: tuple[str, ...] = ()  # the topics of the log that hold messages

    @property
    def has_off_track(self) -> bool:
        """Whether the log records ``/track/off_track`` (without it, failures are unknown: a
        column of nulls, not a run without failures)."""
        return channels.OFF_TRACK in self.topics

    @property
    def score_labels(self) -> list[str]:
        """Labels of the scorers whose ``score:<label>`` columns this table has."""
        return channels.score_labels(self.df.columns)

    @property
    def n_frames(self) -> int:
        return self.df.height

    def measured_fps(self) -> float:
        """Frames per second from the frame timestamps: (n - 1) / (last - first)."""
        return measured_fps(self.df[channels.T_NS].to_numpy())

    def with_identity(self) -> pl.DataFrame:
        """The table with ``simulation``, ``benchmark`` and ``role`` columns in front, ready to be
        concatenated with other simulations (what :mod:`workbench.evaluation` takes)."""
        info = self.simulation
        return self.df.select(
            pl.lit(info.name).alias("simulation"),
            pl.lit(info.benchmark).alias("benchmark"),
            pl.lit(info.role).alias("role"),
            pl.all(),
        )


def measured_fps(t_ns: np.ndarray) -> float:
    """Frame rate measured from timestamps: frames per second of the intervals between them."""
    if len(t_ns) < 2 or t_ns[-1] <= t_ns[0]:
        return float("nan")
    return (len(t_ns) - 1) / ((int(t_ns[-1]) - int(t_ns[0])) / 1e9)


def align_to_frames(
    frame_t_ns: np.ndarray, sample_t_ns: np.ndarray, values: list[Any] | np.ndarray, dtype: Any
) -> pl.Series:
    """Values of one channel aligned to the frames by the rule of this module.

    Args:
        frame_t_ns: ``(n,)`` strictly increasing camera timestamps.
        sample_t_ns: ``(m,)`` non-decreasing sample timestamps.
        values: ``(m,)`` sample values.
        dtype: polars dtype of the result.

    Returns:
        ``(n,)`` series, null where no sample falls on a frame.
    """
    n = len(frame_t_ns)
    result = pl.Series(values=[None] * n, dtype=dtype)
    if len(sample_t_ns) == 0 or n == 0:
        return result
    owner = np.searchsorted(frame_t_ns, sample_t_ns, side="right") - 1  # latest frame at or before
    keep = owner >= 0
    owner = owner[keep]
    vals = pl.Series(values=values, dtype=dtype).filter(pl.Series(keep))
    # The last sample of each frame wins: owners are non-decreasing, so take each run's end.
    last = np.flatnonzero(np.append(np.diff(owner) != 0, True))
    return result.scatter(owner[last], vals.gather(last))


def _reader(path: Path, log: LogReader | None) -> AbstractContextManager[LogReader]:
    """``log`` as it is (the caller closes it), or ``path`` opened for the block."""
    return LogReader(path) if log is None else nullcontext(log)


def read_frame_table(path: str | Path, *, log: LogReader | None = None) -> FrameTable:
    """Read a simulation (or derived) log into a :class:`FrameTable` (from ``log``, an open
    reader of ``path`` that stays open, when given: a caller reading more opens it once)."""
    path = Path(path)
    with _reader(path, log) as log:
        simulation = log.simulation()
        topics = log.topics()
        wanted = [
            t
            for t in topics
            if t in channels.SCALAR_COLUMNS
            or t in channels.FLAG_COLUMNS
            or t == channels.CONDITION
            or t.startswith(channels.UNCERTAINTY_PREFIX)
        ]
        frame_t, messages = log.read_frames_and_json(wanted)
        n = len(frame_t)
        columns: dict[str, pl.Series] = {
            channels.FRAME: pl.Series(np.arange(n, dtype=np.int64)),
            channels.T_NS: pl.Series(frame_t),
        }
        for topic, column in {**channels.SCALAR_COLUMNS, **channels.FLAG_COLUMNS}.items():
            dtype = BASE_SCHEMA[column]
            if topic in messages:
                times, payloads = messages[topic]
                columns[column] = align_to_frames(
                    frame_t, times, [p["value"] for p in payloads], dtype
                )
            else:
                columns[column] = pl.Series(values=[None] * n, dtype=dtype)
        if channels.CONDITION in messages:
            times, payloads = messages[channels.CONDITION]
            columns[channels.CONDITION_NAME] = align_to_frames(
                frame_t, times, [p["name"] for p in payloads], pl.String
            )
            columns[channels.CONDITION_INTENSITY] = align_to_frames(
                frame_t, times, [float(p["intensity"]) for p in payloads], pl.Float64
            )
            # A condition holds until the next one is logged.
            columns[channels.CONDITION_NAME] = columns[channels.CONDITION_NAME].fill_null(
                strategy="forward"
            )
            columns[channels.CONDITION_INTENSITY] = columns[channels.CONDITION_INTENSITY].fill_null(
                strategy="forward"
            )
        else:
            columns[channels.CONDITION_NAME] = pl.Series(values=[None] * n, dtype=pl.String)
            columns[channels.CONDITION_INTENSITY] = pl.Series(values=[None] * n, dtype=pl.Float64)
        for topic in sorted(t for t in messages if t.startswith(channels.UNCERTAINTY_PREFIX)):
            label = topic[len(channels.UNCERTAINTY_PREFIX) :]
            times, payloads = messages[topic]
            fields = sorted(
                {k for p in payloads for k, v in p.items() if isinstance(v, (int, float))}
            )
            for name in ["value"] + [f for f in fields if f != "value"]:
                column = (
                    channels.score_column(label)
                    if name == "value"
                    else channels.score_column(label, name)
                )
                dtype = (
                    pl.Boolean
                    if all(isinstance(p.get(name), bool) for p in payloads if name in p)
                    else pl.Float64
                )
                vals = [p.get(name) for p in payloads]
                if dtype == pl.Float64:
                    vals = [None if v is None else float(v) for v in vals]
                columns[column] = align_to_frames(frame_t, times, vals, dtype)
        scorers = scorer_records(log.metadata(), str(path))
    present = tuple(sorted(t for t, i in topics.items() if i.message_count > 0))
    return FrameTable(
        df=pl.DataFrame(columns), simulation=simulation, scorers=scorers, path=path, topics=present
    )


def read_frame_table_cached(path: str | Path, cache_dir: str | Path | None = None) -> FrameTable:
    """:func:`read_frame_table` with a Parquet cache keyed by the log's sha256.

    The cache holds the frame table and its metadata; a changed log, or a change of the base
    schema (a new channel), gets a new key.
    """
    import hashlib
    import json

    path = Path(path)
    cache = Path(cache_dir) if cache_dir is not None else path.parent / ".workbench-cache"
    digest = sha256_file(path)
    layout = hashlib.sha256(repr(sorted(BASE_SCHEMA.items())).encode()).hexdigest()[:6]
    table_file = cache / f"{path.stem}.{digest[:16]}.{layout}.parquet"
    meta_file = table_file.with_suffix(".json")
    meta = json.loads(meta_file.read_text()) if table_file.exists() and meta_file.exists() else {}
    if "topics" in meta:  # a cache entry written before topics were kept is read again
        return FrameTable(
            df=pl.read_parquet(table_file),
            simulation=SimulationInfo(**meta["simulation"]),
            scorers=meta["scorers"],
            path=path,
            topics=tuple(meta["topics"]),
        )
    table = read_frame_table(path)
    from dataclasses import asdict

    with atomic_path(table_file) as tmp:
        table.df.write_parquet(tmp)
    with atomic_path(meta_file) as tmp:
        tmp.write_text(
            json.dumps(
                {
                    "simulation": asdict(table.simulation),
                    "scorers": table.scorers,
                    "topics": list(table.topics),
                }
            )
        )
    return table


def read_monitor_states(
    path: str | Path, n_frames: int, *, log: LogReader | None = None
) -> dict[str, np.ndarray]:
    """What the online monitor of a monitored run recorded (``/monitor/alarm``,
    ``/monitor/failsafe``): state -> ``(n_frames,)`` bool, each flag holding until the next
    sample; empty for a log without a monitor (``log``: as :func:`read_frame_table`'s)."""
    path = Path(path)
    with _reader(path, log) as log:
        topics = [
            channels.MONITOR_PREFIX + flag
            for flag in channels.MONITOR_FLAGS
            if channels.MONITOR_PREFIX + flag in log.topics()
        ]
        if not topics:
            return {}
        frame_t, messages = log.read_frames_and_json(topics)
    if len(frame_t) != n_frames:
        raise LogFormatError(
            f"{path}: {len(frame_t)} camera frames, but its frame table has {n_frames}"
        )
    states = {}
    for topic in topics:
        times, payloads = messages[topic]
        aligned = align_to_frames(frame_t, times, [bool(p["value"]) for p in payloads], pl.Boolean)
        states[topic[len(channels.MONITOR_PREFIX) :]] = (
            aligned.fill_null(strategy="forward").fill_null(False).to_numpy().astype(bool)
        )
    return states
