"""Safe outputs (workbench.io.atomic): orphaned temporaries of killed processes are removed on
the next write, a folder or an unwritable folder as --out is named with the reason, and the
advisory lock makes a second writer wait."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.factories import REPO, write_udacity_log
from workbench.cli.main import app
from workbench.errors import ConfigError, WorkbenchError
from workbench.io.atomic import atomic_output

runner = CliRunner()

_WRITER = """
import sys, time
from workbench.io.atomic import atomic_output
with atomic_output(sys.argv[1]) as handle:
    handle.write(b"half a file")
    handle.flush()
    print("writing", flush=True)
    time.sleep(120)
"""


def _killed_writer(target: Path) -> Path:
    """Run a writer of ``target`` in another process and kill -9 it mid-write; returns the
    temporary it left behind."""
    child = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(target)],
        stdout=subprocess.PIPE,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert child.stdout.readline().strip() == b"writing"
    child.send_signal(signal.SIGKILL)
    child.wait()
    [orphan] = target.parent.glob(f".{target.name}.*.tmp")
    assert orphan.name == f".{target.name}.{child.pid}.tmp"
    return orphan


def test_a_rerun_removes_the_temporary_of_a_killed_writer(tmp_path):
    target = tmp_path / "out.mcap"
    orphan = _killed_writer(target)
    alive = tmp_path / f".out.mcap.{os.getppid()}.tmp"  # a running process: kept
    alive.write_bytes(b"")
    other = tmp_path / ".other.mcap.999999999.tmp"  # another target's: not ours to judge
    other.write_bytes(b"")
    with atomic_output(target) as handle:
        handle.write(b"whole")
    assert target.read_bytes() == b"whole"
    assert not orphan.exists() and alive.exists() and other.exists()


def test_ingest_rerun_after_kill_leaves_no_orphan(tmp_path):
    folder = write_udacity_log(tmp_path / "run", "icse20", 6)
    out = tmp_path / "run.mcap"
    orphan = _killed_writer(out)
    result = runner.invoke(app, ["ingest", "udacity", str(folder), "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert not orphan.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.mcap"]


def test_remove_orphans_takes_temporary_folders_too(tmp_path):
    from workbench.io.atomic import remove_orphans

    dead = subprocess.Popen(["true"])
    dead.wait()
    staging = tmp_path / f".results.{dead.pid}.tmp"
    (staging / "x").mkdir(parents=True)
    assert remove_orphans(tmp_path / "results") == [staging] and not staging.exists()


def test_out_an_existing_folder_names_the_target_not_the_temporary(tmp_path):
    folder = write_udacity_log(tmp_path / "run", "icse20", 4)
    target = tmp_path / "already-a-folder"
    target.mkdir()
    result = runner.invoke(app, ["ingest", "udacity", str(folder), "--out", str(target)])
    assert result.exit_code == 2, result.output
    assert f"{target}: is a folder, expected the path of a file to write" in result.output
    assert ".tmp" not in result.output and "Traceback" not in result.output


def _write_in(folder: str, queue, what: str = "file") -> None:
    """In a child process without root's rights: try to write into ``folder`` (a file in it,
    or results tables into the folder itself)."""
    if os.geteuid() == 0:
        os.setgid(65534)
        os.setuid(65534)
    try:
        if what == "file":
            with atomic_output(Path(folder) / "out.mcap") as handle:
                handle.write(b"x")
        else:
            import polars as pl

            from workbench.io.tables import write_results

            write_results(folder, {"summary": pl.DataFrame({"x": [1]})}, {})
        queue.put("written")
    except WorkbenchError as error:
        queue.put(f"{type(error).__name__}: {error}")
    except Exception as error:
        queue.put(f"raw {type(error).__name__}: {error}")


@pytest.mark.parametrize("what", ["file", "results"])
def test_a_read_only_folder_names_the_target_and_the_reason(what):
    base = Path(tempfile.mkdtemp(prefix="wb-readonly-"))
    try:
        os.chmod(base, 0o777)  # the unprivileged child may write beside the read-only folder
        readonly = base / "readonly"
        readonly.mkdir(mode=0o555)
        os.chmod(readonly, 0o555)
        queue = multiprocessing.get_context("fork").Queue()
        child = multiprocessing.get_context("fork").Process(
            target=_write_in, args=(str(readonly), queue, what)
        )
        child.start()
        child.join(60)
        message = queue.get(timeout=5)
    finally:
        os.chmod(base / "readonly", 0o755)
        import shutil

        shutil.rmtree(base)
    assert message.startswith("OutputError:"), message
    target = readonly / "out.mcap" if what == "file" else readonly
    assert f"{target}: cannot write" in message and "permission denied" in message
    assert ".tmp" not in message


def _hold(path: str, held: float, queue) -> None:
    from workbench.io.atomic import locked

    with locked(Path(path)):
        queue.put(("acquired", time.monotonic()))
        time.sleep(held)
        queue.put(("released", time.monotonic()))


def test_the_lock_makes_a_second_process_wait_and_leaves_no_file(tmp_path):
    target = tmp_path / "derived.mcap"
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_hold, args=(str(target), 1.0, queue))
    child.start()
    assert queue.get(timeout=30)[0] == "acquired"
    from workbench.io.atomic import locked

    with locked(target):
        mine = time.monotonic()
    child.join(30)
    _, released = queue.get(timeout=5)
    assert mine >= released
    assert list(tmp_path.iterdir()) == []


def test_a_file_where_a_folder_is_expected(tmp_path):
    (tmp_path / "plain").write_text("x")
    with (
        pytest.raises(ConfigError, match="plain is a file, not a folder"),
        atomic_output(tmp_path / "plain" / "out.mcap"),
    ):
        pass
