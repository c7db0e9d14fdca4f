"""How the command line's torch work waits and how many threads it uses.

torch's GNU OpenMP threads spin-wait for each other by default. On the 2-core shared machine
this was written on, a 2-thread torch job next to any other busy process then slowed 3-10x
(the thread it waits for has no core, and the spinning one takes the core it needs): see
``bench/bench_load.py`` and the figures in docs/scoring.md. With the passive wait policy a waiting
thread sleeps instead, and a competing process costs about its fair share. The variables must be
set before torch (libgomp) loads, which is why the CLI's entry module calls
:func:`configure_openmp` first. Work at batch 1 (a model driving the simulator, the online
monitor) gains nothing from a second thread and loses most under load, so it runs on
:data:`ONLINE_THREADS` thread unless told otherwise (``simulate --threads``).
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

ONLINE_THREADS = 1
OPENMP_VARIABLES = ("OMP_NUM_THREADS", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


def configure_openmp(environ: MutableMapping[str, str] | None = None) -> bool:
    """Set ``OMP_WAIT_POLICY=PASSIVE`` unless the user set any of :data:`OPENMP_VARIABLES`
    (then they are left as they are). Returns whether it set it.

    Only effective before torch is first imported.
    """
    env = os.environ if environ is None else environ
    if any(name in env for name in OPENMP_VARIABLES):
        return False
    env["OMP_WAIT_POLICY"] = "PASSIVE"
    return True


def set_torch_threads(threads: int) -> None:
    """Run torch's CPU work on ``threads`` threads (>= 1)."""
    from workbench.errors import UsageError

    if threads < 1:
        raise UsageError(f"--threads must be >= 1, got {threads}")
    import torch

    torch.set_num_threads(threads)
