"""Shared fixtures; the factories themselves live in tests/factories.py."""

from __future__ import annotations

import os

# Tests run on a 2-core machine beside other work: keep torch to one thread.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest


@pytest.fixture(autouse=True, scope="session")
def _torch_threads():
    try:
        import torch
    except ImportError:  # pragma: no cover
        yield
        return
    torch.set_num_threads(1)
    yield
