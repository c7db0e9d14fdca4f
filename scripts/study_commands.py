"""The commands the benchmark study v3 runs (scripts/study_v3.py): one ``workbench`` command,
and jobs that skip themselves when their output exists, run a few at a time."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark_study import _environment, _workbench


def command_line(args: Sequence[str | Path]) -> list[str]:
    return [_workbench(), *map(str, args)]


def run(args: Sequence[str | Path], log: Path | None = None) -> None:
    """Run one ``workbench`` command (output to ``log`` when given); exit when it fails."""
    print("+ workbench " + " ".join(map(str, args)), flush=True)
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") if log else open(os.devnull, "w") as sink:
        code = subprocess.run(
            command_line(args), env=_environment(), stdout=sink if log else None,
            stderr=subprocess.STDOUT if log else None, check=False,
        ).returncode  # fmt: skip
    if code:
        sys.exit(f"study v3: `workbench {' '.join(map(str, args))}` exited with {code}")


@dataclass(frozen=True)
class Job:
    """A ``workbench`` command that makes ``output``; skipped when ``output`` exists (every
    command the study runs writes its output atomically, so present means complete)."""

    output: Path
    args: tuple[str | Path, ...]


def run_jobs(jobs: Sequence[Job], workers: int, log: Path) -> None:
    """Run the jobs whose output is missing, ``workers`` at a time, in the given order (put the
    longest first), each one's output appended to ``log``."""
    todo = [job for job in jobs if not job.output.exists()]
    for job in jobs:
        if job.output.exists():
            print(f"= {job.output} exists")
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        list(pool.map(lambda job: run(job.args, log), todo))
