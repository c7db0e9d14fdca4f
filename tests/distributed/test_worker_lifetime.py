"""N12 (issue #33): the workers of `--executor processes` do not outlive their parent: they
exit when it is killed (SIGKILL: the parent-death signal), and SIGTERM shuts the pool down."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PARENT = (
    "import sys\n"
    "from workbench.distributed.executors import ProcessExecutor\n"
    "from tests.distributed.parked_task import park\n"
    "ProcessExecutor(2).map(park, [(sys.argv[1],), (sys.argv[1],)], [1, 1])\n"
)


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"


def _wait(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_when_their_parent_is_killed(tmp_path, sig):
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(tmp_path)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    workers: list[int] = []
    try:
        started = _wait(lambda: len(list(tmp_path.glob("*.pid"))) == 2, 120)
        assert started, parent.stderr.read().decode() if parent.poll() is not None else "no start"
        workers = [int(p.stem) for p in tmp_path.glob("*.pid")]
        parent.send_signal(sig)
        parent.wait(timeout=30)
        assert parent.returncode != 0
        assert _wait(lambda: not any(_alive(pid) for pid in workers), 30), (
            f"workers {[pid for pid in workers if _alive(pid)]} outlived their parent"
        )
    finally:
        for pid in [parent.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        parent.wait(timeout=30)
        parent.stderr.close()
