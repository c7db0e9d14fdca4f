"""Executors: where the (log, scorer) tasks of ``workbench score`` run.

Both run a module-level function over a list of argument tuples and return the results in task
order; nothing else in the library knows which one ran it.

- :class:`LocalExecutor` (default): in this process, one task after the other; the task gets a
  ``progress`` callback so that a progress bar can move frame by frame.
- :class:`RayExecutor`: one Ray task per item on a running cluster (``address``) or on a local
  Ray instance started for the purpose; the progress bar moves when a task finishes. Log and
  model paths must be reachable from every node (shared storage). Ray is an optional extra
  (``pip install 'misbehaviour-workbench[ray]'``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from workbench.errors import UsageError

EXECUTORS = ("local", "ray")
Advance = Callable[[int], None]


class Executor(Protocol):
    """Runs ``fn(*args, progress=...)`` for every ``args`` in ``tasks``."""

    name: str

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
    ) -> list[Any]:
        """Results in task order. ``weights[i]`` is task i's share of the progress total (its
        frames); ``advance(n)`` is called as the work is done."""
        ...


class LocalExecutor:
    """In-process, sequential; the task itself reports progress frame by frame."""

    name = "local"

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
    ) -> list[Any]:
        return [fn(*args, progress=advance) for args in tasks]


class RayExecutor:
    """One Ray task per item (``num_cpus`` per task).

    Args:
        address: a running cluster (``ray://host:10001`` or ``host:6379``, or ``auto``); None
            starts a local Ray instance (or reuses the one this process already started).
        num_cpus: CPUs reserved per task.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: float = 1.0) -> None:
        self.address = address
        self.num_cpus = num_cpus

    def _ray(self) -> Any:
        try:
            import ray
        except ImportError:
            raise UsageError(
                "--executor ray needs Ray: pip install 'misbehaviour-workbench[ray]' "
                "(or .[ray] in a clone)"
            ) from None
        if not ray.is_initialized():
            try:
                ray.init(address=self.address, logging_level="ERROR", log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as error:
                raise UsageError(
                    f"cannot connect to the Ray cluster at {self.address!r}: {error}"
                ) from None
        return ray

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[tuple[Any, ...]],
        weights: Sequence[int],
        advance: Advance | None = None,
    ) -> list[Any]:
        if not tasks:
            return []
        ray = self._ray()
        remote = ray.remote(num_cpus=self.num_cpus, max_retries=0)(_call_without_progress)
        refs = [remote.remote(fn, args) for args in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref]
                try:
                    results[i] = ray.get(ref)
                except ray.exceptions.RayTaskError as error:
                    # re-raise the task's own exception, so a WorkbenchError keeps its message
                    cause = getattr(error, "cause", None)
                    if isinstance(cause, Exception):
                        raise cause from None
                    raise
                if advance is not None:
                    advance(int(weights[i]))
        return results


def _call_without_progress(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    return fn(*args, progress=None)


def make_executor(name: str, address: str | None = None) -> Executor:
    """``local`` or ``ray`` (``address`` only for ray)."""
    if name == "local":
        if address is not None:
            raise UsageError("--address is only for --executor ray")
        return LocalExecutor()
    if name == "ray":
        return RayExecutor(address)
    raise UsageError(f"unknown executor '{name}'. Available executors: {', '.join(EXECUTORS)}")
