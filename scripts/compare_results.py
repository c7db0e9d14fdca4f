"""Compare two results folders (``workbench evaluate`` / ``replicate`` outputs) table by table.

Usage: .venv/bin/python scripts/compare_results.py DIR_A DIR_B [--rename-protocol OLD=NEW]...
       [--text report.md]

Every ``*.parquet`` of either folder must be in both and equal (``polars.DataFrame.equals``:
same columns, dtypes, row order and values, nulls and NaN equal) once the ``protocol`` values
of DIR_A are renamed as given (a protocol renamed between the two runs). A table that is not
bit-equal but has equal non-float columns and float columns within ``--rtol`` (default 1e-12)
is reported as ``close`` with its largest difference: two runs of the same code can differ in
the last bit where polars sums a group in a different order (the ``summary`` rows averaged
over TTF), so ``close`` passes; ``--exact`` makes it a failure. ``run.json`` must be
equal too, apart from what differs by nature between two runs (wall times). ``--text FILE``
also compares a text file of both folders (e.g. the Markdown report) with the same renaming
applied to DIR_A's words: ``reordered`` (passes) when only the order of its lines differs,
else a diff. Exit status 1 on any difference.
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
from pathlib import Path

import numpy as np
import polars as pl

# run.json fields that differ between two runs by nature (wall-clock seconds).
VOLATILE = ("seconds", "evaluate_seconds")


def _renamed_table(df: pl.DataFrame, renames: dict[str, str]) -> pl.DataFrame:
    if "protocol" not in df.columns or not renames:
        return df
    return df.with_columns(pl.col("protocol").replace(renames))


def _renamed_json(value: object, renames: dict[str, str]) -> object:
    if isinstance(value, dict):
        return {k: _renamed_json(v, renames) for k, v in value.items()}
    if isinstance(value, list):
        return [_renamed_json(v, renames) for v in value]
    if isinstance(value, str):
        return renames.get(value, value)
    return value


def _describe_difference(a: pl.DataFrame, b: pl.DataFrame) -> str:
    if a.columns != b.columns:
        return f"columns differ: {a.columns} vs {b.columns}"
    if a.schema != b.schema:
        changed = [c for c in a.columns if a.schema[c] != b.schema[c]]
        return "dtypes differ: " + ", ".join(f"{c} {a.schema[c]} vs {b.schema[c]}" for c in changed)
    if a.height != b.height:
        return f"{a.height} rows vs {b.height}"
    for column in a.columns:
        if not a[column].equals(b[column]):
            rows = [i for i, (x, y) in enumerate(zip(a[column], b[column], strict=True)) if x != y]
            return f"column '{column}' differs in {len(rows)} row(s), first at row {rows[:1]}"
    return "differs"


def _close(a: pl.DataFrame, b: pl.DataFrame, rtol: float) -> float | None:
    """Largest absolute float difference when everything else is equal and floats are within
    ``rtol`` (relative; absolute below 1e-300), else None."""
    if a.columns != b.columns or a.schema != b.schema or a.height != b.height:
        return None
    largest = 0.0
    for column in a.columns:
        x, y = a[column], b[column]
        if x.equals(y):
            continue
        if x.dtype not in (pl.Float32, pl.Float64):
            return None
        if not (x.is_null() == y.is_null()).all() or not (x.is_nan() == y.is_nan()).all():
            return None
        u, v = (s.fill_null(0.0).fill_nan(0.0).to_numpy() for s in (x, y))
        diff = np.abs(u - v)
        if not (diff <= rtol * np.maximum(np.abs(u), np.abs(v)) + 1e-300).all():
            return None
        largest = max(largest, float(diff.max()))
    return largest


def compare_tables(
    dir_a: Path, dir_b: Path, renames: dict[str, str], rtol: float = 1e-12, exact: bool = False
) -> list[str]:
    """One line per table; lines starting with 'DIFFERENT' or 'MISSING' are failures."""
    lines = []
    names = sorted(
        {p.stem for p in dir_a.glob("*.parquet")} | {p.stem for p in dir_b.glob("*.parquet")}
    )
    for name in names:
        path_a, path_b = dir_a / f"{name}.parquet", dir_b / f"{name}.parquet"
        if not (path_a.is_file() and path_b.is_file()):
            lines.append(f"MISSING   {name}: only in {dir_a if path_a.is_file() else dir_b}")
            continue
        a = _renamed_table(pl.read_parquet(path_a), renames)
        b = pl.read_parquet(path_b)
        close = None if exact else _close(a, b, rtol)
        if a.equals(b):
            lines.append(f"same      {name}: {b.height} rows x {b.width} columns")
        elif close is not None:
            lines.append(f"close     {name}: not bit-equal, largest float difference {close:.3g}")
        else:
            lines.append(f"DIFFERENT {name}: {_describe_difference(a, b)}")
    return lines


def compare_run(dir_a: Path, dir_b: Path, renames: dict[str, str]) -> list[str]:
    files = [d / "run.json" for d in (dir_a, dir_b)]
    if not all(f.is_file() for f in files):
        return [] if not any(f.is_file() for f in files) else ["MISSING   run.json in one folder"]
    a, b = (json.loads(f.read_text()) for f in files)
    a = _renamed_json({k: v for k, v in a.items() if k not in VOLATILE}, renames)
    b = {k: v for k, v in b.items() if k not in VOLATILE}
    if a == b:
        return [f"same      run.json (ignoring {', '.join(VOLATILE)})"]
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    return [f"DIFFERENT run.json: keys {', '.join(keys)}"]


def _renamed_text(text: str, renames: dict[str, str]) -> str:
    for old, new in renames.items():
        text = re.sub(rf"\b{re.escape(old)}\b", new, text)
    return text


def compare_text(dir_a: Path, dir_b: Path, name: str, renames: dict[str, str]) -> list[str]:
    """A text file of both folders, after renaming; ``reordered`` when only the order of its
    lines differs (rows sorted by a renamed protocol name move), which passes."""
    text_a = _renamed_text((dir_a / name).read_text(), renames)
    text_b = (dir_b / name).read_text()
    if text_a == text_b:
        return [f"same      {name} (after renaming)"]
    lines_a, lines_b = text_a.splitlines(), text_b.splitlines()
    if sorted(lines_a) == sorted(lines_b):
        moved = sum(x != y for x, y in zip(lines_a, lines_b, strict=True))
        return [f"reordered {name}: the same {len(lines_b)} lines, {moved} in another place"]
    diff = difflib.unified_diff(lines_a, lines_b, "A", "B", lineterm="", n=0)
    return [f"DIFFERENT {name}:", *list(diff)[:40]]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir_a", type=Path)
    parser.add_argument("dir_b", type=Path)
    parser.add_argument("--rename-protocol", action="append", default=[], metavar="OLD=NEW")
    parser.add_argument("--text", action="append", default=[], metavar="FILE")
    parser.add_argument("--rtol", type=float, default=1e-12)
    parser.add_argument("--exact", action="store_true", help="'close' tables fail too")
    args = parser.parse_args()
    renames = dict(item.split("=", 1) for item in args.rename_protocol)
    lines = compare_tables(args.dir_a, args.dir_b, renames, args.rtol, args.exact)
    lines += compare_run(args.dir_a, args.dir_b, renames)
    for name in args.text:
        lines += compare_text(args.dir_a, args.dir_b, name, renames)
    print(f"{args.dir_a} vs {args.dir_b}" + (f" (protocol renamed {renames})" if renames else ""))
    for line in lines:
        print("  " + line)
    failed = [line for line in lines if line.startswith(("DIFFERENT", "MISSING"))]
    close = [line for line in lines if line.startswith(("close", "reordered"))]
    if failed:
        verdict = f"{len(failed)} difference(s)"
    elif close:
        verdict = f"EQUAL ({len(close)} close or reordered, the rest identical)"
    else:
        verdict = "IDENTICAL"
    print(f"  => {verdict}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
