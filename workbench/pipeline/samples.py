"""``samples``: a copy of the shipped sample data in a folder of the user's.

The README's examples name ``sample_logs/...``; an installed tool keeps those files in its
package data, so ``workbench samples --out sample_logs`` copies them (logs, the Udacity example,
the models) into the current folder, after which the examples run as written.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from workbench.errors import SettingError
from workbench.io.atomic import atomic_output, sha256_file
from workbench.resources import sample_logs_dir


@dataclass
class SamplesCopy:
    """What :func:`copy_samples` did: files written now and files already there, identical."""

    source: Path
    out: Path
    copied: list[Path] = field(default_factory=list)
    up_to_date: list[Path] = field(default_factory=list)


def shipped_files(folder: Path) -> list[Path]:
    """Every file under ``folder`` except hidden ones (caches, temporary files), relative."""
    return sorted(
        path.relative_to(folder)
        for path in folder.rglob("*")
        if path.is_file() and not any(p.startswith(".") for p in path.relative_to(folder).parts)
    )


def copy_samples(out: Path, source: Path | None = None) -> SamplesCopy:
    """Copy the shipped sample data into ``out`` (each file atomically).

    A file already in ``out`` with the same bytes is left alone (a rerun copies nothing); one
    with other bytes is never overwritten: that is a :class:`SettingError` naming it.
    """
    source = source or sample_logs_dir()
    out = Path(out)
    if out.resolve() == source.resolve():
        raise SettingError(
            "out", f"{out}: that is the shipped sample data itself; choose another {{out}}"
        )
    files = shipped_files(source)
    differing = [
        rel
        for rel in files
        if (out / rel).exists() and sha256_file(out / rel) != sha256_file(source / rel)
    ]
    if differing:
        listed = ", ".join(str(out / rel) for rel in differing[:5])
        raise SettingError(
            "out",
            f"{listed}{' ...' if len(differing) > 5 else ''}: already there with other content; "
            "nothing copied (remove them or choose another {out})",
        )
    result = SamplesCopy(source=source, out=out)
    for rel in files:
        target = out / rel
        if target.exists():
            result.up_to_date.append(target)
            continue
        with open(source / rel, "rb") as src, atomic_output(target) as dst:
            shutil.copyfileobj(src, dst)
        result.copied.append(target)
    return result
