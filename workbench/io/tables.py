"""Result tables of an evaluation as Parquet files in one folder, replaced as a set.

A results folder holds ``<name>.parquet`` for each table (``frames``, ``windows``,
``thresholds``, ``failures``, ``summary``, ``comparisons``, and ``auc``, ``simulations``,
``conformance`` where computed) and ``run.json`` (configuration, protocol(s), inputs). Columns
are documented in ``docs/evaluation.md``.

Every table of a run carries the run's id (Parquet key-value metadata ``workbench_run_id``, also
``run_id`` in ``run.json``). :func:`write_results` writes the whole set into a temporary sibling
folder first, then renames the tables into place and ``run.json`` last: ``run.json`` is the
commit mark. An interrupted write leaves the previous run whole (or, if it stopped among the
renames, a folder without ``run.json`` that readers refuse), and :func:`read_table` refuses a
table of another run, so tables of two runs are never read side by side.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import polars as pl

from workbench.errors import LogFormatError, link_loop, no_such
from workbench.io.atomic import (
    atomic_path,
    prepare_target,
    remove_orphans,
    temporary_path,
    write_error,
    write_failure,
)

RUN_FILE = "run.json"
RUN_ID = "run_id"
RUN_ID_KEY = "workbench_run_id"  # Parquet key-value metadata of every table of a run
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
    """Write one stand-alone table as Parquet (zstd), atomically (not part of a run's set)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        df.write_parquet(tmp, compression="zstd")
    return path


def write_results(
    out_dir: str | Path, tables: dict[str, pl.DataFrame], run: dict[str, Any]
) -> list[Path]:
    """Replace the results in ``out_dir`` (created if needed) by ``tables`` and ``run.json``,
    as one set (see the module docstring). Other files in the folder (a report, a benchmark
    table) are left alone; tables of the previous run that this one lacks are removed.

    Returns:
        The paths written, ``run.json`` last.
    """
    out = Path(out_dir)
    prepare_target(out, folder=True)
    remove_orphans(out)
    staging = temporary_path(out)
    try:
        staging.mkdir()
        _write_set(out, staging, tables, run)
    except OSError as error:
        raise write_error(out, error) from None
    except Exception as error:  # a library's own words for a full disk (polars: ComputeError)
        failure = write_failure(out, error)
        if failure is None:
            raise
        raise failure from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return [out / f"{name}.parquet" for name in tables] + [out / RUN_FILE]


def _write_set(
    out: Path, staging: Path, tables: dict[str, pl.DataFrame], run: dict[str, Any]
) -> None:
    """Write the set into ``staging``, then rename it into ``out``, ``run.json`` last."""
    run_id = uuid.uuid4().hex
    for name, df in tables.items():
        df.write_parquet(
            staging / f"{name}.parquet", compression="zstd", metadata={RUN_ID_KEY: run_id}
        )
    record = {**run, RUN_ID: run_id, "tables": sorted(tables)}
    (staging / RUN_FILE).write_text(json.dumps(record, indent=2, sort_keys=True, default=str))
    _fsync_folder_files(staging)
    out.mkdir(exist_ok=True)
    # From here until the last rename the folder has no commit mark: readers refuse it.
    (out / RUN_FILE).unlink(missing_ok=True)
    for stale in out.glob("*.parquet"):
        if stale.stem not in tables and _run_id_of(stale) is not None:
            stale.unlink()
    for name in tables:
        os.replace(staging / f"{name}.parquet", out / f"{name}.parquet")
    os.replace(staging / RUN_FILE, out / RUN_FILE)


def _fsync_folder_files(folder: Path) -> None:
    for path in folder.iterdir():
        with open(path, "rb") as handle:
            os.fsync(handle.fileno())


def _run_id_of(path: Path) -> str | None:
    """The run id a table carries (None: a stand-alone table, or one written before run ids)."""
    try:
        return pl.read_parquet_metadata(path).get(RUN_ID_KEY)
    except Exception:  # noqa: BLE001 - not a readable Parquet file: read_table says so
        return None


def _check_same_run(results_dir: Path, path: Path) -> None:
    """A table of a run must belong to the run that ``run.json`` commits; a table without a
    run id is trusted only where ``run.json`` has no id or lists no table of its name (older
    results, or a stand-alone table such as ``bench_scorers``)."""
    table_id = _run_id_of(path)
    run_path = results_dir / RUN_FILE
    if table_id is None:
        run = read_run(results_dir) if run_path.is_file() else {}
        if run.get(RUN_ID) is not None and path.stem in run.get("tables", ()):
            raise LogFormatError(
                f"{path}: {path.name} carries no run id, while run.json commits run "
                f"{run[RUN_ID]} with a table of that name: the table was written by an older "
                "workbench or copied in, not by this run; evaluate again"
            )
        return
    if not run_path.is_file():
        raise LogFormatError(
            f"{results_dir}: no run.json beside {path.name}: the run that wrote this folder "
            "did not finish (interrupted?); evaluate again"
        )
    committed = read_run(results_dir).get(RUN_ID)
    if committed != table_id:
        raise LogFormatError(
            f"{path}: {path.name} belongs to another run (run id {table_id}, while run.json "
            f"commits {committed}): the folder mixes tables of two runs; evaluate again"
        )


def read_table(results_dir: str | Path, name: str) -> pl.DataFrame:
    """One table of a results folder.

    Raises:
        LogFormatError: the folder or the table is missing or unreadable, or the table belongs
            to another run than the folder's ``run.json``.
    """
    path = Path(results_dir) / f"{name}.parquet"
    if link_loop(path) is not None:
        raise LogFormatError(no_such(path, "Parquet table"))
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
    _check_same_run(Path(results_dir), path)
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
