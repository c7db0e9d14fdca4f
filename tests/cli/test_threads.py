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
