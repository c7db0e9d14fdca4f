"""Safe outputs, in one place: atomic writes (a temporary file beside the target, renamed into
place on success), clear errors when the target cannot be written, the overwrite guard of
commands that must not replace an input or a file they did not make, advisory locks for
read-modify-write outputs, and the removal of temporaries that a killed process left behind.

Temporaries are named ``.NAME.PID.tmp`` (``.NAME.PID.tmp.SUFFIX`` for libraries that look at
the suffix; ``NAME`` is replaced by a hash of it where the result would exceed NAME_MAX); a
later write of ``NAME`` removes those whose process is gone.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import shutil
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO

from workbench.errors import ConfigError, OutputError, SettingError, link_loop, no_such

_TEMPORARY = re.compile(r"\.(?P<pid>\d+)\.tmp(\..*)?")


NAME_MAX = 255  # bytes of one file name on the usual file systems


def _hashed(name: str) -> str:
    return "long-" + hashlib.sha256(os.fsencode(name)).hexdigest()[:32]


def _sibling_stem(target: Path, tail: str) -> str:
    """``target``'s name for a hidden sibling ``.STEM<tail>``: the name itself, or a hash of it
    when the sibling's name would exceed NAME_MAX (a target of 240-255 bytes is valid, its
    ``.NAME.PID.tmp`` is not)."""
    name = target.name
    return name if len(os.fsencode(f".{name}{tail}")) <= NAME_MAX else _hashed(name)


def temporary_path(target: Path, suffix: str = "") -> Path:
    """The temporary sibling this process writes ``target`` through."""
    tail = f".{os.getpid()}.tmp{suffix}"
    return target.with_name(f".{_sibling_stem(target, tail)}{tail}")


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def remove_orphans(target: Path) -> list[Path]:
    """Remove the temporaries of ``target`` (files or folders) whose writing process is gone.

    Only ``.NAME.PID.tmp*`` of this target's name are considered, and only those whose PID no
    longer runs on this machine (a live process, or one of another user, keeps its file).
    """
    prefixes = (f".{target.name}", f".{_hashed(target.name)}")
    removed: list[Path] = []
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return removed
    for entry in entries:
        prefix = next((p for p in prefixes if entry.name.startswith(p)), None)
        if prefix is None:
            continue
        match = _TEMPORARY.fullmatch(entry.name[len(prefix) :])
        if match is None or _process_alive(int(match["pid"])):
            continue
        path = Path(entry.path)
        with contextlib.suppress(OSError):
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
    return removed


def _reason(error: OSError) -> str:
    if error.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if error.errno == errno.EROFS:
        return "read-only file system"
    if error.errno == errno.ENOSPC:
        return "no space left on the device"
    return error.strerror or type(error).__name__


def prepare_target(target: Path, *, folder: bool = False) -> None:
    """Check that ``target`` can be written as a file (or a ``folder``) and create its parent.

    Raises:
        ConfigError: ``target`` is an existing folder where a file is expected (or a file where a
            folder is expected), or its parent is a file.
        OutputError: the parent folder cannot be created or written, or a symbolic link on the
            way leads back to itself.
    """
    if link_loop(target) is not None:
        raise OutputError(no_such(target, "folder to write into" if folder else "file to write"))
    if not folder and target.is_dir():
        raise ConfigError(f"{target}: is a folder, expected the path of a file to write")
    if folder and target.exists() and not target.is_dir():
        raise ConfigError(f"{target}: is a file, expected a folder to write into")
    parent = target.parent
    for ancestor in (parent, *parent.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise ConfigError(
                    f"{target}: cannot write here, {ancestor} is a file, not a folder"
                )
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(
            f"{target}: cannot create the folder {parent} ({_reason(error)})"
        ) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{target}: cannot write into {parent} (permission denied)")
    if folder and target.is_dir() and not os.access(target, os.W_OK | os.X_OK):
        raise OutputError(f"{target}: cannot write into this folder (permission denied)")


_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)  # no room: the disk, the quota, the file


def write_failure(target: Path, error: BaseException) -> OutputError | None:
    """The :class:`OutputError` naming ``target`` when ``error`` says that there is no room
    for it: an ``OSError`` of a full disk or quota, a library's own error quoting one ("No
    space left on device (os error 28)", as polars reports it), or any error of a library
    writer once the folder has no free byte left (rerun's "File-writer thread shut down");
    None for any other error (it propagates as it is)."""
    if isinstance(error, OutputError | ConfigError) or not isinstance(error, Exception):
        return None
    code = error.errno if isinstance(error, OSError) else None
    if code is None:
        quoted = re.search(r"(?:os error|Errno) (\d+)", str(error))
        code = int(quoted.group(1)) if quoted else None
    if code is None and _no_free_space(target.parent):
        code = errno.ENOSPC
    if code not in _FULL:
        return None
    return write_error(target, OSError(code, os.strerror(code)))


def _no_free_space(folder: Path) -> bool:
    try:
        return shutil.disk_usage(folder)[2] == 0
    except OSError:
        return False


def write_error(target: Path, error: OSError) -> OutputError:
    """The :class:`OutputError` of an ``OSError`` met writing ``target`` (names the target and
    the reason, never a temporary's name)."""
    return OutputError(f"{target}: cannot write it ({_reason(error)} in {target.parent})")


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on a clean exit rename it to ``path``.

    An exception (or an interrupt) removes the temporary file, so a failed command never leaves
    a half-written output and never replaces a good one.

    Raises:
        ConfigError: ``path`` is a folder.
        OutputError: the folder of ``path`` cannot be written.
    """
    target = Path(path)
    prepare_target(target)
    remove_orphans(target)
    tmp = temporary_path(target)
    try:
        handle = open(tmp, mode)  # noqa: SIM115 - closed below on every path
    except OSError as error:
        raise write_error(target, error) from None
    try:
        yield handle
        handle.flush()
        os.fsync(handle.fileno())
        handle.close()
        _replace(tmp, target)
    except BaseException as error:
        with contextlib.suppress(OSError):  # closing flushes: on a full disk it fails again
            handle.close()
        tmp.unlink(missing_ok=True)
        failure = write_failure(target, error)
        if failure is not None:
            raise failure from None
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` for libraries that write by name (Parquet,
    safetensors, rerun); rename it into place on a clean exit, remove it otherwise."""
    target = Path(path)
    prepare_target(target)
    remove_orphans(target)
    tmp = temporary_path(target, target.suffix)
    try:
        yield tmp
        _replace(tmp, target)
    except BaseException as error:
        tmp.unlink(missing_ok=True)
        failure = write_failure(target, error)
        if failure is not None:
            raise failure from None
        raise


def _replace(tmp: Path, target: Path) -> None:
    try:
        os.replace(tmp, target)
    except IsADirectoryError:
        raise ConfigError(f"{target}: is a folder, expected the path of a file to write") from None
    except OSError as error:
        raise write_error(target, error) from None


def guard_overwrite(
    target: str | Path,
    inputs: Iterable[str | Path],
    *,
    force: bool,
    describe: Callable[[Path], str | None] | None = None,
) -> bool:
    """Refuse an output that would destroy something: one of the ``inputs`` (the same file, also
    through symbolic or hard links), or any existing file unless ``force``.

    Args:
        target: the output about to be written.
        inputs: the files the command reads.
        force: replace an existing file that is not an input.
        describe: says what an existing file is when it is one of ours (e.g. "a workbench log
            of simulation X"), None when it is not.

    Returns:
        True when ``target`` exists and will be replaced.

    Raises:
        ConfigError: ``target`` is a folder; SettingError: an input, or exists without ``force``.
    """
    target = Path(target)
    prepare_target(target)
    if not target.exists():
        return False
    found = os.stat(target)
    for path in inputs:
        with contextlib.suppress(OSError):
            mine = os.stat(path)
            if (mine.st_dev, mine.st_ino) == (found.st_dev, found.st_ino):
                raise SettingError(
                    "out",
                    f"{target}: is the input {path}; writing there would destroy it "
                    "(choose another {out})",
                )
    if force:
        return True
    kind = describe(target) if describe is not None else None
    if kind:
        raise SettingError("force", f"{target}: exists ({kind}); pass {{force}} to replace it")
    raise SettingError(
        "force",
        f"{target}: exists and is not a workbench log; refusing to replace it "
        "(pass {force} to replace it anyway)",
    )


@contextlib.contextmanager
def locked(path: str | Path) -> Iterator[None]:
    """Hold an exclusive advisory lock (``fcntl.flock``) on ``.NAME.lock`` beside ``path``;
    waits while another process holds it.

    For outputs that are read, merged and rewritten (derived logs), so that two commands writing
    the same file take turns instead of the last rename silently dropping the other's work. The
    lock file is removed on release; a lock file of a killed process is simply taken over.
    """
    import fcntl

    target = Path(path)
    prepare_target(target)
    lock = target.with_name(f".{_sibling_stem(target, '.lock')}.lock")
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise write_error(lock, error) from None
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            on_disk = os.stat(lock)
        except FileNotFoundError:
            on_disk = None
        held = os.fstat(fd)
        # The holder before us removed the file after we opened it: lock the new one instead.
        if on_disk is not None and (on_disk.st_dev, on_disk.st_ino) == (held.st_dev, held.st_ino):
            break
        os.close(fd)
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)
        os.close(fd)


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()
