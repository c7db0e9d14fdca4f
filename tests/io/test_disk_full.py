"""N13, N15 (issue #33): a disk that fills up while an output is written. The writers get a
file whose writes fail with ENOSPC (as a full disk makes them), and every writer must remove
its temporary and name its target, never print a bare OSError or a library's own error."""

from __future__ import annotations

import errno
import io
import os
from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from cli.main import app
from workbench.errors import OutputError
from workbench.io import atomic

runner = CliRunner()


class FullDisk(io.RawIOBase):
    """A file on a full disk: ``room`` bytes fit, then every write, and the flush that
    closing does, fail with ENOSPC (the real file is closed all the same)."""

    def __init__(self, path: str | os.PathLike, mode: str, room: int) -> None:
        self.inner = open(path, mode)  # noqa: SIM115 - closed in close()
        self.room = room

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:  # noqa: ANN001
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.inner.write(data)

    def fileno(self) -> int:
        return self.inner.fileno()

    def tell(self) -> int:
        return self.inner.tell()

    def close(self) -> None:
        if not self.closed:
            self.inner.close()
            super().close()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _full_disk(monkeypatch, room: int = 1000, only: str = "") -> None:
    real_open = open

    def fake_open(path, mode="r", *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        if "w" in mode and only in str(path):
            return FullDisk(path, mode, room)
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(atomic, "open", fake_open, raising=False)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if ".tmp" in p.name)


def test_atomic_output_removes_its_temporary_and_names_the_target(tmp_path, monkeypatch):
    _full_disk(monkeypatch)
    target = tmp_path / "out.bin"
    with pytest.raises(OutputError) as caught, atomic.atomic_output(target) as handle:
        handle.write(b"x" * 5000)
    assert (
        str(caught.value)
        == f"{target}: cannot write it (no space left on the device in {tmp_path})"
    )
    assert _leftovers(tmp_path) == [] and not target.exists()


def test_a_campaign_on_a_full_disk_says_so_and_leaves_no_temporary(tmp_path, monkeypatch):
    campaign = tmp_path / "c.toml"
    campaign.write_text('duration_s = 0.5\ntrack = "oval"\n[[runs]]\nname = "r"\n')
    _full_disk(monkeypatch, room=20_000)
    out = tmp_path / "logs"
    result = runner.invoke(app, ["simulate", "campaign", str(campaign), "--out", str(out), "-q"])
    assert result.exit_code == 1, result.output
    assert f"{out / 'r.mcap'}: cannot write it (no space left on the device" in result.output
    assert "Traceback" not in result.output and "Errno" not in result.output
    assert _leftovers(tmp_path) == [] and not (out / "r.mcap").exists()


def test_a_parquet_writer_on_a_full_disk_names_the_results_folder(tmp_path, monkeypatch):
    """polars reports a full disk as its own ComputeError, not as an OSError."""
    from workbench.io.tables import write_results

    def no_space(self, path, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        Path(path).write_bytes(b"PAR1")  # a part written before the disk filled up
        raise pl.exceptions.ComputeError("No space left on device (os error 28)")

    monkeypatch.setattr(pl.DataFrame, "write_parquet", no_space)
    out = tmp_path / "res"
    with pytest.raises(OutputError, match=r"res: cannot write it \(no space left on the device"):
        write_results(out, {"summary": pl.DataFrame({"a": [1]})}, {"command": "test"})
    assert _leftovers(tmp_path) == []


def test_a_library_writer_on_a_full_disk_is_named_by_its_target(tmp_path, monkeypatch):
    """A writer that says only 'thread shut down' (rerun's) is named by its target when the
    disk has no room left."""
    target = tmp_path / "view.rrd"
    monkeypatch.setattr(atomic.shutil, "disk_usage", lambda _: (100, 100, 0))
    full = pytest.raises(OutputError, match="view.rrd: cannot write it .no space left")
    with full, atomic.atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("File-writer thread shut down prematurely")
    assert _leftovers(tmp_path) == [] and not target.exists()


def test_a_report_that_cannot_be_written_leaves_no_figure_behind(tmp_path, monkeypatch):
    from tests.evaluation.test_evaluate_cli import _logs

    out = tmp_path / "res"
    logs = [str(p) for p in _logs(tmp_path)]
    assert runner.invoke(app, ["evaluate", *logs, "--out", str(out), "-q"]).exit_code == 0
    _full_disk(monkeypatch, only="report.md")
    result = runner.invoke(app, ["report", str(out), "-q"])
    assert result.exit_code == 1, result.output
    assert f"{out / 'report.md'}: cannot write it (no space left" in result.output
    assert not (out / "report.html").exists() and not list(out.glob("report_figures/*.png"))
    assert _leftovers(tmp_path) == []


def test_names_near_name_max_get_hashed_temporary_and_lock_names(tmp_path):
    """N23: a 250-byte name is a valid file name, but '.NAME.PID.tmp' and '.NAME.lock' are not."""
    target = tmp_path / ("r" * 245 + ".mcap")
    with atomic.locked(target), atomic.atomic_output(target) as handle:
        handle.write(b"data")
    assert target.read_bytes() == b"data"
    with atomic.atomic_path(target) as tmp:
        assert len(tmp.name.encode()) <= 255
        tmp.write_bytes(b"more")
    assert target.read_bytes() == b"more"
    orphan = atomic.temporary_path(target).with_name(
        atomic.temporary_path(target).name.replace(f".{os.getpid()}.", ".999999999.")
    )
    orphan.write_bytes(b"left by a killed writer")
    assert atomic.remove_orphans(target) == [orphan]
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]
