"""The published evaluation of the ICST 2024 replication package: ``results/<fps>_fps/
t<conf>/<model>.csv``, one row per (simulation, TTF) with its threshold, counts and failure ids
(the layout: :mod:`workbench.io.icst2024`)."""

from __future__ import annotations

import re
from pathlib import Path

import polars as pl

from workbench.errors import LogFormatError
from workbench.io.icst2024 import RESULTS_DIR, _parse_id_list, _simulation_name

_PUBLISHED_COLUMNS = (
    "simulation_name",
    "ttm",
    "threshold",
    "failures",
    "detected",
    "undetected",
    "undetectable",
    "FailureIDs",
    "detected_failure_ids",
    "undetected_failure_ids",
    "undetectable_failure_ids",
)


def _published_row(r: dict, model: str, confidence: float, where: str) -> dict:
    """One row of a published table, typed; ``LogFormatError`` naming ``where`` otherwise."""
    try:
        return {
            "model": model,
            "simulation": _simulation_name(r["simulation_name"]),
            "confidence": confidence,
            "ttf": float(r["ttm"]),
            "threshold": float(r["threshold"]),
            "failures": int(r["failures"]),
            "detected": int(r["detected"]),
            "undetected": int(r["undetected"]),
            "undetectable": int(r["undetectable"]),
            "failure_ids": _parse_id_list(r["FailureIDs"], where),
            "detected_ids": _parse_id_list(r["detected_failure_ids"], where),
            "undetected_ids": _parse_id_list(r["undetected_failure_ids"], where),
            "undetectable_ids": _parse_id_list(r["undetectable_failure_ids"], where),
        }
    except (TypeError, ValueError) as error:
        raise LogFormatError(f"{where}: expected numbers in the count columns ({error})") from None


PUBLISHED_SCHEMA = {
    "model": pl.String,
    "simulation": pl.String,
    "confidence": pl.Float64,
    "ttf": pl.Float64,
    "threshold": pl.Float64,
    "failures": pl.Int64,
    "detected": pl.Int64,
    "undetected": pl.Int64,
    "undetectable": pl.Int64,
    "failure_ids": pl.List(pl.Int64),
    "detected_ids": pl.List(pl.Int64),
    "undetected_ids": pl.List(pl.Int64),
    "undetectable_ids": pl.List(pl.Int64),
}
_ID_COLUMNS = {
    "FailureIDs": "failure_ids",
    "detected_failure_ids": "detected_ids",
    "undetected_failure_ids": "undetected_ids",
    "undetectable_failure_ids": "undetectable_ids",
}


def _typed_rows(table: pl.DataFrame, model: str, confidence: float) -> pl.DataFrame | None:
    """The rows of one published table as :func:`_published_row` types them, in one pass
    (lists decoded as JSON); None when a cell does not read that way (a bare number for a
    list, a word for a count)."""

    def id_list(column: str) -> pl.Expr:
        text = pl.col(column).str.strip_chars()
        empty = text.is_null() | (text == "")
        return pl.when(empty).then(pl.lit("[]")).otherwise(text).str.json_decode(pl.List(pl.Int64))

    try:
        typed = table.select(
            pl.lit(model).alias("model"),
            pl.col("simulation_name")
            .str.replace_all("\\", "/", literal=True)
            .str.strip_chars("/")
            .alias("simulation"),
            pl.lit(confidence).alias("confidence"),
            pl.col("ttm").cast(pl.Float64).alias("ttf"),
            pl.col("threshold").cast(pl.Float64),
            *[
                pl.col(c).cast(pl.Int64)
                for c in ("failures", "detected", "undetected", "undetectable")
            ],
            *[id_list(column).alias(name) for column, name in _ID_COLUMNS.items()],
        )
    except pl.exceptions.PolarsError:
        return None
    return typed.cast(PUBLISHED_SCHEMA)


def published_folder(path: str | Path, fps: int = 35) -> Path:
    """The folder of published results of a replication-package folder (its
    ``results/<fps>_fps``), or ``path`` itself when it holds no such folder (a folder of
    ``t<conf>/<model>.csv`` files, e.g. the ``results/35_fps`` of a full clone)."""
    nested = Path(path) / RESULTS_DIR / f"{fps}_fps"
    return nested if nested.is_dir() else Path(path)


def read_published_results(folder: str | Path) -> pl.DataFrame:
    """The published evaluation rows under ``<folder>/t<conf>/<model>.csv`` (the folder
    ``results/35_fps`` of the package; :func:`published_folder` finds it).

    The model is the file's stem (the tables of the baselines, ``SelfOracle.csv`` and
    ``ThirdEye.csv``, have no ``model`` column).

    Returns:
        Columns ``model``, ``simulation``, ``confidence`` (``t999`` -> 0.999), ``ttf``,
        ``threshold``, ``failures``, ``detected``, ``undetected``, ``undetectable`` and the lists
        ``failure_ids``, ``detected_ids``, ``undetected_ids``, ``undetectable_ids``; empty when
        the folder is absent.
    """
    root = Path(folder)
    parts = []
    for path in sorted(root.glob("t*/*.csv")):
        match = re.fullmatch(r"t(\d+)", path.parent.name)
        if not match:
            continue
        confidence = float("0." + match.group(1))
        try:
            table = pl.read_csv(path, infer_schema=False)
        except Exception as error:
            raise LogFormatError(
                f"{path}: not a readable published table (empty or cut?): {error}"
            ) from None
        missing = [c for c in _PUBLISHED_COLUMNS if c not in table.columns]
        if missing:
            raise LogFormatError(
                f"{path}: expected the published columns {', '.join(_PUBLISHED_COLUMNS)};"
                f" missing {', '.join(missing)}"
            )
        typed = _typed_rows(table, path.stem, confidence)
        if typed is None:
            # a cell the one-pass typing cannot read: row by row, naming the row if it is bad
            rows = [
                _published_row(r, path.stem, confidence, f"{path}: row {i + 2}")
                for i, r in enumerate(table.iter_rows(named=True))
            ]
            typed = pl.DataFrame(rows, schema=PUBLISHED_SCHEMA)
        parts.append(typed)
    return pl.concat(parts) if parts else pl.DataFrame(schema=PUBLISHED_SCHEMA)
