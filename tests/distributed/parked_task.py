"""A task for the process pool that says where it runs and then waits (helper of
test_worker_lifetime: spawned workers import it by module name)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def park(folder: str, progress=None) -> None:  # noqa: ANN001 - the executors' calling convention
    """Write ``<folder>/<pid>.pid``, then wait far longer than any test runs."""
    del progress
    Path(folder, f"{os.getpid()}.pid").write_text("")
    time.sleep(300)
