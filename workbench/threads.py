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
import sys
from collections.abc import Iterator, MutableMapping
from contextlib import contextmanager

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


# glibc's mallopt parameters (<malloc.h>)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_MAX = 32 << 20  # glibc's ceiling on 64-bit (4 MiB x sizeof(long))
TRIM_THRESHOLD = 1 << 30


def keep_freed_memory() -> bool:
    """Ask glibc's allocator to keep freed memory for reuse (a fixed 32 MiB mmap threshold, a
    1 GiB trim threshold) instead of handing it back to the kernel. Returns whether it could
    (glibc only; elsewhere nothing changes).

    torch frees a batch's activations (megabytes each) and allocates the next batch's: above
    glibc's default thresholds every such block is a fresh ``mmap`` whose pages the kernel
    faults in and zeroes again. Scoring a sample log with DE5, MC-Dropout S = 32 and ThirdEye
    spent 4.5-4.7 of 45 CPU seconds in the kernel that way, and 0.5 with these settings (same
    scores: the allocator's policy changes where memory comes from, not what is computed). The
    cost is memory the process keeps until it exits, at most its own peak.
    """
    import ctypes

    if not sys.platform.startswith("linux"):
        return False
    try:
        # the process's own symbols, libc's among them: ctypes.util.find_library("c") would
        # run ldconfig in a subprocess (16 ms here) at every start of the CLI and its workers
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )


def check_threads(threads: int) -> None:
    """Refuse a thread count below one (a :class:`SettingError` naming ``threads``)."""
    from workbench.errors import SettingError

    if threads < 1:
        raise SettingError("threads", f"{{threads}} must be at least 1, got {threads}")


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run the block with ``threads`` torch CPU threads (the previous count restored after),
    when torch is in use at all: a model driver or an online monitor has imported it; an
    expert run never loads torch for this.

    Batch-1 inference does too little work per call to share out: with more threads than
    one, the extra ones mostly spin-wait, and on a busy machine a step takes many times
    longer (100 DE5-driven frames under load: 20.7 s with torch's default, 1.2 s with one).
    """
    check_threads(threads)
    if "torch" not in sys.modules:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
