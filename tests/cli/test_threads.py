"""The CLI's OpenMP policy: threads that sleep when they wait, unless the user chose otherwise."""

from __future__ import annotations

import os
import subprocess
import sys

from workbench.threads import OPENMP_VARIABLES, configure_openmp


def test_passive_waiting_is_set_only_when_the_user_set_no_openmp_variable():
    env: dict[str, str] = {}
    assert configure_openmp(env) and env == {"OMP_WAIT_POLICY": "PASSIVE"}
    for name in OPENMP_VARIABLES:
        chosen = {name: "7"}
        assert not configure_openmp(chosen) and chosen == {name: "7"}


def test_the_entry_module_sets_it_before_torch_loads():
    env = {k: v for k, v in os.environ.items() if k not in OPENMP_VARIABLES}
    code = (
        "import sys, os, workbench.cli.main; "
        "print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["PASSIVE", "False"]


def test_keep_freed_memory_sets_glibcs_thresholds_or_reports_that_it_cannot(monkeypatch):
    import ctypes

    from workbench import threads

    calls = []

    class FakeLibc:
        def mallopt(self, param, value):
            calls.append((param, value))
            return 1

    monkeypatch.setattr(ctypes, "CDLL", lambda name: FakeLibc())
    monkeypatch.setattr(threads.sys, "platform", "linux")
    assert threads.keep_freed_memory() is True
    assert calls == [(threads.M_MMAP_THRESHOLD, 32 << 20), (threads.M_TRIM_THRESHOLD, 1 << 30)]
    monkeypatch.setattr(threads.sys, "platform", "darwin")
    calls.clear()
    assert threads.keep_freed_memory() is False and calls == []
