"""The timing files of the ICST 2024 replication package (its ``performance testing/`` folder).

Each ``<run>.dat`` is a memory_profiler (``mprof run``) recording of one script run: a
``CMDLINE <python> <script>`` line, then ``MEM <MiB> <unix time>`` samples every 0.1 s. The
runs are named after what they scored: ``DE<n>`` (a deep ensemble of n members; ``DE0`` the
script without a member), ``MCD_S<n>`` (MC-Dropout, n samples), ``SelfOracle``, ``ThirdEye``,
with a suffix for a variant (``_m``, ``_cached``; the package does not say what ``_m`` is).
The files do not say how many frames a run scored.
"""

from __future__ import annotations

import re
from pathlib import Path

import polars as pl

from workbench.errors import LogFormatError

COSTS_DIR = "performance testing"
COSTS_SCHEMA = {
    "run": pl.String,
    "method": pl.String,
    "size": pl.Int64,
    "variant": pl.String,
    "script": pl.String,
    "seconds": pl.Float64,
    "peak_mib": pl.Float64,
    "samples": pl.Int64,
}
_RUN = re.compile(r"(?P<method>DE|MCD_S|SelfOracle|ThirdEye)(?P<size>\d*)(?:_(?P<variant>\w+))?")
_METHODS = {"DE": "deep_ensemble", "MCD_S": "mc_dropout", "SelfOracle": "selforacle"}


def read_profile(path: str | Path) -> dict:
    """One ``.dat`` file: its script, wall time (last - first sample), peak memory, samples.

    Raises:
        LogFormatError: a line that is neither ``CMDLINE`` nor ``MEM <MiB> <time>``, or fewer
            than two samples.
    """
    path = Path(path)
    script, memory, stamps = None, [], []
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if fields[0] == "CMDLINE":
            script = fields[-1]
            continue
        try:
            if fields[0] != "MEM" or len(fields) != 3:
                raise ValueError
            memory.append(float(fields[1]))
            stamps.append(float(fields[2]))
        except ValueError:
            raise LogFormatError(
                f"{path}: line {number}: expected 'MEM <MiB> <unix time>' (mprof), got"
                f" {line[:60]!r}"
            ) from None
    if len(stamps) < 2:
        raise LogFormatError(f"{path}: expected at least two MEM samples, found {len(stamps)}")
    return {
        "script": script,
        "seconds": stamps[-1] - stamps[0],
        "peak_mib": max(memory),
        "samples": len(stamps),
    }


def read_package_costs(data_dir: str | Path) -> pl.DataFrame:
    """Every ``performance testing/<run>.dat`` of a package folder, one row per run (schema
    :data:`COSTS_SCHEMA`; ``method`` as the workbench names scorers, ``size`` members or
    samples); empty when the folder is absent. Files named otherwise are left out."""
    folder = Path(data_dir) / COSTS_DIR
    rows = []
    for path in sorted(folder.glob("*.dat")) if folder.is_dir() else []:
        match = _RUN.fullmatch(path.stem)
        if not match:
            continue
        size = match.group("size")
        rows.append(
            {
                "run": path.stem,
                "method": _METHODS.get(match.group("method"), match.group("method").lower()),
                "size": int(size) if size else None,
                "variant": match.group("variant") or "",
                **read_profile(path),
            }
        )
    return pl.DataFrame(rows, schema=COSTS_SCHEMA)
