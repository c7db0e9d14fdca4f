"""Result tables of an evaluation as Parquet files in one folder, written atomically.

A results folder holds ``<name>.parquet`` for each table (``frames``, ``windows``,
``thresholds``, ``failures``, ``summary``, ``comparisons``, and ``auc``, ``simulations``,
``conformance`` where computed) and ``run.json`` (configuration, protocol(s), inputs), written
last. Columns are documented in ``docs/evaluation.md``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import polars as pl

from workbench.errors import LogFormatError
from workbench.io.atomic import atomic_output, atomic_path

RUN_FILE = "run.json"
THRESHOLDS = "thresholds"
THRESHOLD_COLUMNS = (
    "scorer",
    "benchmark",
    "confidence",
    "threshold",
    "shape",
    "scale",
    "n_windows",
    "protocol",
    "aggregation",
)


def write_table(df: pl.DataFrame, path: str | Path) -> Path:
    """Write one table as Parquet (zstd), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        df.write_parquet(tmp, compression="zstd")
    return path


def write_results(
    out_dir: str | Path, tables: dict[str, pl.DataFrame], run: dict[str, Any]
) -> list[Path]:
    """Write every table and then ``run.json`` into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [write_table(df, out / f"{name}.parquet") for name, df in tables.items()]
    with atomic_output(out / RUN_FILE, "w") as handle:
        json.dump({**run, "tables": sorted(tables)}, handle, indent=2, sort_keys=True, default=str)
    written.append(out / RUN_FILE)
    return written


def read_table(results_dir: str | Path, name: str) -> pl.DataFrame:
    """One table of a results folder.

    Raises:
        LogFormatError: the folder or the table is missing or unreadable.
    """
    path = Path(results_dir) / f"{name}.parquet"
    if not path.is_file():
        present = (
            sorted(p.stem for p in Path(results_dir).glob("*.parquet"))
            if Path(results_dir).is_dir()
            else []
        )
        raise LogFormatError(
            f"{results_dir}: no table '{name}' ({path.name} missing; "
            f"tables present: {', '.join(present) or 'none'})"
        )
    try:
        return pl.read_parquet(path)
    except Exception as error:  # noqa: BLE001 - pyarrow/polars raise several types
        raise LogFormatError(f"{path}: not a readable Parquet table: {error}") from None


def has_table(results_dir: str | Path, name: str) -> bool:
    return (Path(results_dir) / f"{name}.parquet").is_file()


def read_run(results_dir: str | Path) -> dict[str, Any]:
    """``run.json`` of a results folder (empty dict when absent)."""
    path = Path(results_dir) / RUN_FILE
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except ValueError as error:
        raise LogFormatError(f"{path}: not valid JSON: {error}") from None


def load_thresholds(results_dir: str | Path) -> pl.DataFrame:
    """The ``thresholds`` table of a results folder written by ``evaluate`` or ``replicate``.

    Columns: ``scorer``, ``benchmark``, ``confidence``, ``threshold``, ``shape``, ``scale``,
    ``n_windows``, ``protocol``, ``aggregation`` (and ``model`` for ``replicate``, plus
    ``n_fitted``, ``nominal_simulations``). Pick one value with
    ``workbench.evaluation.threshold_for``.

    Raises:
        LogFormatError: no table, or a table without those columns.
    """
    table = read_table(results_dir, THRESHOLDS)
    missing = [c for c in THRESHOLD_COLUMNS if c not in table.columns]
    if missing:
        raise LogFormatError(
            f"{results_dir}/{THRESHOLDS}.parquet lacks the column(s) {', '.join(missing)}"
        )
    return table
