"""Executors: where the (log, scorer) tasks of ``workbench score`` run.

Both run a module-level function over a list of argument tuples and return the results in task
order; nothing else in the library knows which one ran it.

- :class:`LocalExecutor` (default): in this process, one task after the other; the task gets a
  ``progress`` callback so that a progress bar can move frame by frame.
- :class:`ProcessExecutor`: a pool of ``jobs`` worker processes on this machine, one torch
  thread each; the progress bar moves when a task finishes. Measured here (2 cores, the demo's
  four sample logs and four scorers): two one-thread processes took 66.5 s where one process
  with two threads took 91.9 s: MC-Dropout's mask drawing, ThirdEye's small passes and the
  frame decoding leave the second thread of one process idle much of the time.
- :class:`RayExecutor`: one Ray task per item on a running cluster (``address``) or on a local
  Ray instance started for the purpose; the progress bar moves when a task finishes. Log and
  model paths must be reachable from every node (shared storage). Ray is an optional extra
  (``pip install 'misbehaviour-workbench[ray]'``).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, Protocol

from workbench.errors import SettingError, WorkbenchError

EXECUTORS = ("local", "processes", "ray")
Advance = Callable[[int], None]
OnResult = Callable[[int, Any], None]


class Executor(Protocol):
    """Runs ``fn(*args, progress=...)`` for every ``args`` in ``tasks``."""

    name: str
    # whether tasks run side by side (worker processes, a cluster) or one after the other in
    # this process: a caller groups its work by it (score: one task per log in-process, so
    # that its frames are decoded once; one per (log, scorer) otherwise)
    parallel: bool

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        """Results in task order. ``weights[i]`` is task i's share of the progress total (its
        frames); ``advance(n)`` is called as the work is done; ``on_result(i, result)`` as
        each task finishes, in this process (so that what is finished can be written before
        the rest is done: an interrupted run keeps it). With ``on_result`` the results are
        handed over, not kept (the list holds None): how many are held at once is then the
        executor's matter (one task's in-process, where they run one after the other)."""
        ...


class LocalExecutor:
    """In-process, sequential; the task itself reports progress frame by frame."""

    name = "local"
    parallel = False

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        finished = ((i, fn(*args, progress=advance)) for i, args in enumerate(tasks))
        return _in_task_order(finished, weights, None, on_result)


class ProcessExecutor:
    """``jobs`` worker processes (spawned, so no thread pool of this process is inherited), one
    torch thread each; tasks go to the next free worker.

    Args:
        jobs: worker processes (None: the machine's CPU count).
    """

    name = "processes"
    parallel = True

    def __init__(self, jobs: int | None = None) -> None:
        if jobs is not None and jobs < 1:
            raise SettingError("jobs", f"{{jobs}} must be >= 1, got {jobs}")
        self.jobs = jobs or os.cpu_count() or 1

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        if not tasks:
            return []
        workers = min(self.jobs, len(tasks))
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(
            workers, mp_context=context, initializer=_worker_start, initargs=(os.getpid(),)
        )
        try:
            with _sigterm_raises():
                futures = {
                    pool.submit(_call_in_worker, fn, args): i for i, args in enumerate(tasks)
                }
                finished = ((futures[f], f.result()) for f in as_completed(futures))
                results = _in_task_order(finished, weights, advance, on_result)
        except BaseException:
            _stop(pool)  # SIGTERM, Ctrl-C or a failed task: no worker goes on without us
            raise
        pool.shutdown()
        return results


class Terminated(SystemExit):
    """SIGTERM arrived while the pool ran: the pool is stopped, then the process exits as a
    process killed by SIGTERM reports it (128 + 15)."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While the pool runs, SIGTERM raises :class:`Terminated` in the main thread (so that the
    pool is shut down and the outputs' temporaries removed) instead of ending the process."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: Any) -> None:
        raise Terminated(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stop(pool: Any) -> None:
    """Cancel what has not started and end the workers now (a running task is abandoned)."""
    processes = list(getattr(pool, "_processes", None) or {})
    pool.shutdown(wait=False, cancel_futures=True)
    for pid in processes:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _worker_start(parent: int) -> None:
    """Worker start: die with the parent (:func:`_die_with`), then one torch thread each."""
    _die_with(parent)
    _one_thread()


def _die_with(parent: int) -> None:
    """End this worker when ``parent`` dies, even by SIGKILL (which no handler sees): Linux's
    parent-death signal, and elsewhere (or should the parent already be gone) a daemon thread
    that checks the parent's pid once a second. A worker left behind would hold the caller's
    stdout open (a pipeline waiting for its end hangs) and hundreds of MB of memory."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _one_thread() -> None:
    """One torch thread, OpenMP threads that sleep when they wait (the policy must be set
    before torch loads, which this runs before)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from workbench.threads import keep_freed_memory

    keep_freed_memory()  # as the CLI does: reuse freed tensor memory (workbench/threads.py)
    import torch

    torch.set_num_threads(1)


def _call_in_worker(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """Run a task in a worker; an error whose class cannot cross the process boundary (its
    constructor takes other arguments than the message) comes back as its nearest base class
    that can, with the same message, so that the CLI still names the problem and exits alike."""
    try:
        return _call_without_progress(fn, args)
    except WorkbenchError as error:
        raise _picklable(error) from None


def _picklable(error: WorkbenchError) -> WorkbenchError:
    for cls in type(error).__mro__:
        if not (isinstance(cls, type) and issubclass(cls, WorkbenchError)):
            continue
        candidate = error if cls is type(error) else cls(str(error))
        try:
            pickle.loads(pickle.dumps(candidate))
        except Exception:
            continue
        return candidate
    return WorkbenchError(str(error))


class RayExecutor:
    """One Ray task per item (``num_cpus`` per task).

    Args:
        address: a running cluster (``ray://host:10001`` or ``host:6379``, or ``auto``); None
            starts a local Ray instance (or reuses the one this process already started).
        num_cpus: CPUs reserved per task.
    """

    name = "ray"
    parallel = True

    def __init__(self, address: str | None = None, num_cpus: float = 1.0) -> None:
        self.address = address
        self.num_cpus = num_cpus

    def _ray(self) -> Any:
        try:
            import ray
        except ImportError:
            raise SettingError(
                "executor",
                "{executor} ray needs Ray: pip install 'misbehaviour-workbench[ray]' "
                "(or .[ray] in a clone)",
            ) from None
        if not ray.is_initialized():
            try:
                ray.init(address=self.address, logging_level="ERROR", log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as error:
                raise SettingError(
                    "address", f"cannot connect to the Ray cluster at {self.address!r}: {error}"
                ) from None
        return ray

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        if not tasks:
            return []
        ray = self._ray()
        remote = ray.remote(num_cpus=self.num_cpus, max_retries=0)(_call_without_progress)
        refs = [remote.remote(fn, args) for args in tasks]
        return _in_task_order(_ray_finished(ray, refs), weights, advance, on_result)


def _ray_finished(ray: Any, refs: list[Any]) -> Iterator[tuple[int, Any]]:
    """(task index, result) of each Ray task as it finishes."""
    index = {ref: i for i, ref in enumerate(refs)}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            try:
                yield index[ref], ray.get(ref)
            except ray.exceptions.RayTaskError as error:
                # re-raise the task's own exception, so a WorkbenchError keeps its message
                cause = getattr(error, "cause", None)
                if isinstance(cause, Exception):
                    raise cause from None
                raise


def _in_task_order(
    finished: Iterable[tuple[int, Any]],
    weights: Sequence[int],
    advance: Advance | None,
    on_result: OnResult | None = None,
) -> list[Any]:
    """Results of tasks that finish in any order, put back in task order; ``advance`` gets each
    task's weight and ``on_result`` its index and result as it finishes (then the result is
    not kept: the caller holds what it needs, and a finished log's maps can be freed)."""
    results: list[Any] = [None] * len(weights)
    for i, value in finished:
        if on_result is None:
            results[i] = value
        if advance is not None:
            advance(int(weights[i]))
        if on_result is not None:
            on_result(i, value)
    return results


def _call_without_progress(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    return fn(*args, progress=None)


def make_executor(name: str, address: str | None = None, jobs: int | None = None) -> Executor:
    """``local``, ``processes`` (``jobs`` workers) or ``ray`` (``address`` only for ray)."""
    if address is not None and name != "ray":
        raise SettingError(("address", "executor"), "{address} is only for {executor} ray")
    if jobs is not None and name != "processes":
        raise SettingError(("jobs", "executor"), "{jobs} is only for {executor} processes")
    if name == "local":
        return LocalExecutor()
    if name == "processes":
        return ProcessExecutor(jobs)
    if name == "ray":
        return RayExecutor(address)
    raise SettingError(
        "executor", f"unknown executor '{name}'. Available executors: {', '.join(EXECUTORS)}"
    )
