"""Executors: local (default, in-process) and Ray (one task per log and scorer)."""

from __future__ import annotations

from workbench.distributed.executors import (
    EXECUTORS,
    Executor,
    LocalExecutor,
    RayExecutor,
    make_executor,
)

__all__ = ["EXECUTORS", "Executor", "LocalExecutor", "RayExecutor", "make_executor"]
