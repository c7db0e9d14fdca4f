"""The unit of work of `workbench score`: some scorers run over one log, which is read and
decoded once for all of them (:func:`run_scorers`, what an executor runs)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchError
from workbench.io import channels
from workbench.io.atomic import sha256_file
from workbench.resources import portable_model_name
from workbench.scoring.registry import ScorerSpec


@dataclass
class ScorerRun:
    """The result of one (log, scorer) task: what goes into the derived log."""

    spec: ScorerSpec
    t_ns: np.ndarray  # (n,) camera timestamps
    # output -> {"score": (n,), "mean": (n,), ..., "n_samples": int}
    outputs: dict[str, dict[str, Any]]
    images: dict[str, list[bytes]]  # output -> n PNG attention maps (ThirdEye with maps=1)
    model_sha256: dict[str, str]
    source_sha256: str
    seconds: float


def model_hashes(spec: ScorerSpec, root: Path | None) -> dict[str, str]:
    """Model file (``sample:NAME`` for a shipped one, else relative where possible) -> sha256."""
    return {portable_model_name(path, root): sha256_file(path) for path in spec.model_paths(root)}


@dataclass
class LogTaskResult:
    """The result of one task: the runs of some scorers over one log, the log read and decoded
    once for all of them, and the wall seconds of each stage (``read``, ``decode``, each
    scorer's label; ``write`` is added when the output is written)."""

    runs: list[ScorerRun]
    stage_seconds: dict[str, float]


def run_scorers(
    log_path: str,
    specs: Sequence[ScorerSpec],
    batch_size: int,
    root: str | None,
    source_sha256: str,
    progress: Callable[[int], None] | None = None,
) -> LogTaskResult:
    """Score every camera frame of one log with each of ``specs`` (the unit of work of an
    executor): each batch of frames is read and decoded once and handed to every scorer, as a
    read-only array, so that no scorer can change what the next one sees.

    Raises:
        MissingChannelError: the log has no ``/camera/front``.
        LogFormatError: a frame is not a decodable image (names the frame).
        ModelError: a model file is missing or of the wrong architecture.
    """
    from workbench.io.log_reader import LogReader

    root_path = None if root is None else Path(root)
    tasks = [_ScorerTask(spec, root_path) for spec in specs]
    stages = {"read": 0.0, "decode": 0.0} | {spec.label: 0.0 for spec in specs}
    like: tuple[int, tuple[int, ...]] | None = None  # the log's first frame, for its size
    with LogReader(log_path) as log:
        batches = iter(log.iter_camera(batch_size=batch_size))
        while True:
            started = time.perf_counter()
            batch = next(batches, None)
            stages["read"] += time.perf_counter() - started
            if batch is None:
                break
            started = time.perf_counter()
            frames = batch.decode(f"{log_path}: {channels.CAMERA}", like)
            frames.setflags(write=False)
            stages["decode"] += time.perf_counter() - started
            like = like or (int(batch.frame[0]), frames.shape[1:])
            for task in tasks:
                started = time.perf_counter()
                task.score(log_path, batch, frames)
                stages[task.spec.label] += time.perf_counter() - started
            if progress is not None:
                progress(len(frames) * len(tasks))
    runs = [task.result(source_sha256, stages[task.spec.label]) for task in tasks]
    return LogTaskResult(runs, stages)


class _ScorerTask:
    """One scorer's part of :func:`run_scorers`: its model, hashes and the results so far."""

    def __init__(self, spec: ScorerSpec, root: Path | None) -> None:
        self.spec = spec
        self.hashes = model_hashes(spec, root)
        self.scorer = spec.build(root)
        self.scorer.reset()
        self.times: list[np.ndarray] = []
        self.parts: dict[str, list[Any]] = {o: [] for o in spec.outputs}
        self.images: dict[str, list[bytes]] = {}

    def score(self, log_path: str, batch: Any, frames: np.ndarray) -> None:
        """Score one batch; a non-finite or negative score is an error naming the frame."""
        from workbench.io.derived import encode_attention_map

        results = self.scorer.score(frames)
        for output in self.spec.outputs:
            result = results[output]
            bad = np.flatnonzero(~np.isfinite(result.score) | (result.score < 0))
            if bad.size:
                frame = int(batch.frame[bad[0]])
                raise WorkbenchError(
                    f"{log_path}: scorer '{self.spec.label}' gave frame {frame} the score "
                    f"{result.score[bad[0]]}; expected a finite, non-negative number"
                )
            self.parts[output].append(result)
            if result.maps is not None:
                pngs = self.images.setdefault(output, [])
                pngs.extend(encode_attention_map(m) for m in result.maps)
        self.times.append(batch.t_ns)

    def result(self, source_sha256: str, seconds: float) -> ScorerRun:
        from workbench.scoring.base import FrameScores

        outputs: dict[str, dict[str, Any]] = {}
        for output, results in self.parts.items():
            joined = FrameScores.concat(results)
            fields = joined.fields()
            outputs[output] = {"score": joined.score, **fields, "n_samples": joined.n_samples}
        return ScorerRun(
            spec=self.spec,
            t_ns=np.concatenate(self.times) if self.times else np.zeros(0, np.int64),
            outputs=outputs,
            images=self.images,
            model_sha256=self.hashes,
            source_sha256=source_sha256,
            seconds=seconds,
        )
