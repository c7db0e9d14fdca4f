"""Reader of the ICST 2024 replication-package layout (``shared/icst2024`` or a full clone).

Layout (upstream repository ``misbehaviour-prediction-with-uncertainty-quantification``):

- ``plots/uncertainty/<METHOD>/<benchmark>/<simulation>/<model>.csv`` and, for top-level
  nominal runs, ``plots/uncertainty/<METHOD>/<simulation>/<model>.csv``: one row per camera
  frame, column ``0`` = the score (variance of the predicted steering angle; higher = more
  uncertain).
- ``results/**/<model>.csv``: the published evaluation, with a ``FailureIDs`` column (onset
  frames) per simulation (Windows separators: ``icse20\\DAVE2-Track1-DayNight``).
- ``failures.csv`` (shared subset only): ``simulation,failure_onsets``.

The per-frame off-track series were not published: :func:`frame_table` takes it from a
function of the simulation (``workbench.evaluation.offtrack`` rebuilds it from the onsets and
the published undetectable sets); by default every onset is one off-track frame.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl

from workbench.errors import LogFormatError

SCORES_DIR = Path("plots") / "uncertainty"
RESULTS_DIR = Path("results")
FAILURES_FILE = "failures.csv"
SCORE_CSV_COLUMN = "0"

# The calibration groups of the paper (README of shared/icst2024) and of the package's 35 fps
# run: its evaluate_models_v2.py / evaluate_models_dynamic_fps.py calibrate condition "icse20"
# on icse20/DAVE2-Track1-Normal and every other on gauss-journal-track1-nominal.
CALIBRATION: dict[str, tuple[str, ...]] = {
    "icse20": ("icse20/DAVE2-Track1-Normal",),
    "ood": ("gauss-journal-track1-nominal",),
    "mutants": ("gauss-journal-track1-nominal",),
}
# The package's 15 fps run (results/15_fps): evaluate_models.py evaluates every simulation with
# condition "icse20" against DAVE2-Track1-Normal, and the compute_fp_and_tn / compute_tp_and_fn
# it imports (scripts/evaluate_failure_prediction_heatmaps_scores.py) fix 15 fps for that
# condition; its tables hold one threshold per model and level for all three benchmarks.
CALIBRATION_15_FPS: dict[str, tuple[str, ...]] = {
    benchmark: ("icse20/DAVE2-Track1-Normal",) for benchmark in CALIBRATION
}
# fixed frame rate of a published run of the package -> its calibration groups
PACKAGE_CALIBRATION: dict[int, dict[str, tuple[str, ...]]] = {
    35: CALIBRATION,
    15: CALIBRATION_15_FPS,
}


def calibration_for(fps: float) -> dict[str, tuple[str, ...]]:
    """The calibration groups of the package's run at ``fps`` (:data:`PACKAGE_CALIBRATION`);
    the paper's (:data:`CALIBRATION`) at a rate the package published nothing for."""
    return PACKAGE_CALIBRATION.get(int(fps), CALIBRATION) if fps == int(fps) else CALIBRATION


NOMINAL_SIMULATIONS = ("icse20/DAVE2-Track1-Normal", "gauss-journal-track1-nominal")


def find_score_files(data_dir: str | Path) -> pl.DataFrame:
    """Every score CSV under ``plots/uncertainty``.

    Returns:
        Columns ``method`` (``DE``/``MC``/...), ``simulation`` (``icse20/DAVE2-Track1-Fog`` or a
        top-level name), ``benchmark`` (the first path part), ``model`` (the CSV's stem), ``path``.

    Raises:
        LogFormatError: no ``plots/uncertainty`` folder or no CSV in it.
    """
    root = Path(data_dir) / SCORES_DIR
    if not root.is_dir():
        raise LogFormatError(
            f"{data_dir}: expected the replication-package folder {SCORES_DIR}/<METHOD>/...,"
            " not found"
        )
    rows = []
    for path in sorted(root.glob("*/**/*.csv")):
        parts = path.relative_to(root).parts
        if len(parts) not in (3, 4):
            continue
        method, *sim_parts, _ = parts
        rows.append(
            {
                "method": method,
                "simulation": "/".join(sim_parts),
                "benchmark": sim_parts[0],
                "model": path.stem,
                "path": str(path),
            }
        )
    if not rows:
        raise LogFormatError(
            f"{root}: no score CSV found (expected <METHOD>/<benchmark>/<simulation>/<model>.csv)"
        )
    return pl.DataFrame(rows)


def _parse_id_list(text: str | None, where: str) -> list[int]:
    if text is None or text.strip() in ("", "[]"):
        return []
    try:
        value = ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        raise LogFormatError(
            f"{where}: expected a list of frame numbers like '[12, 40]', got {text[:60]!r}"
        ) from None
    if isinstance(value, int):
        value = [value]
    return [int(v) for v in value]


def _simulation_name(text: str) -> str:
    return text.replace("\\", "/").strip("/")


def qualified_names(names: Iterable[str], known: Iterable[str]) -> dict[str, str]:
    """Bare published name -> the simulation of ``known`` it stands for.

    The package's 15 fps tables of the uncertainty models name a simulation without its
    benchmark folder (``DAVE2-Track1-DayNight``, ``xai-track1-fog-10``) where its other tables
    write ``icse20\\DAVE2-Track1-DayNight``; a bare name stands for the one simulation of
    ``known`` whose last path part it is. Names with a folder, and bare names that match no
    simulation or several, are left out (kept as they are).
    """
    by_stem: dict[str, list[str]] = {}
    for name in set(known):
        by_stem.setdefault(name.rsplit("/", 1)[-1], []).append(name)
    return {
        name: by_stem[name][0]
        for name in set(names)
        if "/" not in name and len(by_stem.get(name, ())) == 1 and by_stem[name][0] != name
    }


def read_failures(data_dir: str | Path, prefer: str = "35_fps") -> dict[str, list[int]]:
    """Failure onsets (frame numbers) per anomalous simulation.

    From ``failures.csv`` when present, otherwise from the ``FailureIDs`` column of the
    ``results/**/*.csv`` files: the first file that names a simulation, files under
    ``results/<prefer>/`` first, then in sorted path order.

    Raises:
        LogFormatError: neither source exists, or a list cannot be parsed.
    """
    data_dir = Path(data_dir)
    file = data_dir / FAILURES_FILE
    if file.is_file():
        table = pl.read_csv(file, schema_overrides={"failure_onsets": pl.String})
        for column in ("simulation", "failure_onsets"):
            if column not in table.columns:
                raise LogFormatError(
                    f"{file}: expected a column '{column}', found {', '.join(table.columns)}"
                )
        return {
            _simulation_name(row["simulation"]): sorted(
                _parse_id_list(row["failure_onsets"], f"{file}: row {i + 2}")
            )
            for i, row in enumerate(table.iter_rows(named=True))
        }
    onsets: dict[str, list[int]] = {}
    results = (
        sorted((data_dir / RESULTS_DIR).glob("**/*.csv"))
        if (data_dir / RESULTS_DIR).is_dir()
        else []
    )
    results.sort(
        key=lambda p: prefer not in p.relative_to(data_dir).parts
    )  # stable: sorted within each group
    for path in results:
        try:
            table = pl.read_csv(path, infer_schema=False)
        except Exception:
            continue
        if "FailureIDs" not in table.columns or "simulation_name" not in table.columns:
            continue
        for i, row in enumerate(table.select("simulation_name", "FailureIDs").iter_rows()):
            name = _simulation_name(row[0])
            if name not in onsets:
                onsets[name] = sorted(_parse_id_list(row[1], f"{path}: row {i + 2}"))
    if not onsets:
        raise LogFormatError(
            f"{data_dir}: no failure onsets found (expected {FAILURES_FILE} or results/**/*.csv"
            " with a FailureIDs column)"
        )
    return onsets


def read_scores(path: str | Path) -> np.ndarray:
    """The per-frame scores of one score CSV, ``(n,)`` float64.

    Raises:
        LogFormatError: an empty or unreadable file, or a score that is NaN or missing (named
            by its row; evaluate refuses NaN scores too, and a NaN would bias the fit).
    """
    if Path(path).is_file() and Path(path).stat().st_size == 0:
        raise LogFormatError(
            f"{path}: empty file, expected a CSV with a column '{SCORE_CSV_COLUMN}'"
        )
    try:
        table = pl.read_csv(
            path, columns=[SCORE_CSV_COLUMN], schema_overrides={SCORE_CSV_COLUMN: pl.Float64}
        )
    except Exception as error:
        raise LogFormatError(
            f"{path}: expected a CSV with a numeric column '{SCORE_CSV_COLUMN}': {error}"
        ) from None
    scores = table[SCORE_CSV_COLUMN].to_numpy()
    bad = np.flatnonzero(np.isnan(scores))
    if bad.size:
        raise LogFormatError(
            f"{path}: row {bad[0] + 2}: the score is NaN or missing ({bad.size} row(s) in all); "
            "expected a number for every frame"
        )
    return scores


def read_scores_many(paths: list[str]) -> list[np.ndarray]:
    """:func:`read_scores` of each path, the files read in one polars scan (one plan for all,
    not one per file); file by file, so that an error names its file, when that scan fails."""
    if not paths:
        return []
    try:
        table = (
            pl.scan_csv(
                paths,
                schema_overrides={SCORE_CSV_COLUMN: pl.Float64},
                include_file_paths="__path",
            )
            .select(SCORE_CSV_COLUMN, "__path")
            .collect()
        )
    except Exception:
        return [read_scores(path) for path in paths]
    sizes = dict(table.group_by("__path").len().iter_rows())
    values = table[SCORE_CSV_COLUMN].to_numpy()
    ends = np.cumsum([sizes.get(str(path), 0) for path in paths])
    # a path polars names differently, or a NaN or missing score: file by file, which names it
    if ends[-1] != values.size or np.isnan(values).any():
        return [read_scores(path) for path in paths]
    return np.split(values, ends[:-1])


# simulation name, number of frames -> its off-track series, (n,) bool
OffTrackOf = Callable[[str, int], np.ndarray]


def onsets_only(onsets: dict[str, list[int]]) -> OffTrackOf:
    """The off-track series of :func:`frame_table` by default: each onset one off-track frame."""

    def off_track(name: str, n_frames: int) -> np.ndarray:
        off = np.zeros(n_frames, dtype=bool)
        for onset in onsets.get(name, []):
            if not 1 <= onset < n_frames:
                raise LogFormatError(
                    f"failure onset {onset} outside the simulation's frames [1, {n_frames})"
                )
            off[onset] = True
        return off

    return off_track


def frame_table(
    files: pl.DataFrame,
    onsets: dict[str, list[int]],
    *,
    fps: float,
    nominal: tuple[str, ...] = NOMINAL_SIMULATIONS,
    label: str | None = None,
    off_track: OffTrackOf | None = None,
) -> pl.DataFrame:
    """The long frame table of one model's score CSVs (the rows of ``find_score_files`` for it).

    Args:
        files: rows of :func:`find_score_files` for one model.
        onsets: :func:`read_failures`; simulations neither in it nor in ``nominal`` are left out.
        fps: the frame rate of the rebuilt timestamps (``t_ns = frame * 1e9 / fps``).
        nominal: names of the nominal simulations.
        label: scorer label of the score column (default: the method folder, ``DE``/``MC``).
        off_track: the off-track series of an anomalous simulation (its name and number of
            frames -> ``(n,)`` bool); default :func:`onsets_only`. It raises
            ``LogFormatError`` for an onset outside the simulation.

    Returns:
        Columns ``simulation``, ``benchmark``, ``role``, ``frame``, ``t_ns``, ``off_track``,
        ``score:<label>``.
    """
    off_track = off_track or onsets_only(onsets)
    parts, identity, columns = [], [], set()
    rows = [
        row
        for row in files.iter_rows(named=True)
        if row["simulation"] in nominal or row["simulation"] in onsets
    ]
    for row, scores in zip(rows, read_scores_many([r["path"] for r in rows]), strict=True):
        name = row["simulation"]
        n = scores.size
        role = "nominal" if name in nominal else "anomalous"
        try:
            off = off_track(name, n) if role == "anomalous" else np.zeros(n, dtype=bool)
        except LogFormatError as error:
            raise LogFormatError(f"{row['path']}: {error}") from None
        identity.append((name, row["benchmark"], role, n))
        parts.append((off, scores))
        columns.add(f"score:{label or row['method']}")
    if not parts:
        return pl.DataFrame()
    if len(columns) > 1:
        raise LogFormatError(
            f"score files of several methods ({', '.join(sorted(columns))}) for one frame table:"
            " expected the files of one model"
        )
    # one table from the concatenated arrays, not a small polars table per simulation
    frame = np.concatenate([np.arange(off.size, dtype=np.int64) for off, _ in parts])
    body = pl.DataFrame(
        {
            "frame": frame,
            "t_ns": np.round(frame * (1e9 / fps)).astype(np.int64),
            "off_track": np.concatenate([off for off, _ in parts]),
            columns.pop(): np.concatenate([scores for _, scores in parts]),
        }
    )
    # the constant columns repeated once for every simulation (polars, not Python lists)
    names = pl.DataFrame(
        identity,
        schema={"simulation": pl.String, "benchmark": pl.String, "role": pl.String, "n": pl.Int64},
        orient="row",
    ).filter(pl.col("n") > 0)
    repeated = names.select(
        pl.col(c).repeat_by("n").explode() for c in ("simulation", "benchmark", "role")
    )
    return pl.concat([repeated, body], how="horizontal")


@dataclass
class ModelFrames:
    """What of one model's score CSVs can be evaluated under the paper's calibration groups.

    Attributes:
        model: the model (score CSV stem).
        frames: its long frame table (:func:`frame_table`); None when nothing is evaluable.
        calibration: the calibration groups whose nominal run the model has, for
            the benchmarks it has failure onsets of.
        notes: why the model is skipped (``frames`` None), or which benchmarks are left out.
    """

    model: str
    frames: pl.DataFrame | None
    calibration: dict[str, tuple[str, ...]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def model_frames(
    files: pl.DataFrame,
    onsets: dict[str, list[int]],
    model: str,
    *,
    fps: float,
    off_track: OffTrackOf | None = None,
    calibration: Mapping[str, tuple[str, ...]] | None = None,
) -> ModelFrames:
    """The frame table of one model, restricted to the benchmarks it can be calibrated for.

    Each benchmark needs its calibration run (``calibration``, default
    :func:`calibration_for` ``fps``): a benchmark whose nominal
    run the model lacks is left out (and said so in ``notes``); a model without any, without a
    readable CSV (a full clone holds CSVs of other shapes) or without an anomalous simulation
    with known onsets is skipped, with the reason in ``notes``.
    """
    calibration = calibration or calibration_for(fps)
    mine = files.filter(pl.col("model") == model)
    present = set(mine["simulation"].to_list())
    evaluable = {
        b for b, name in zip(mine["benchmark"], mine["simulation"], strict=True) if name in onsets
    }
    usable = {b: sims for b, sims in calibration.items() if set(sims) <= present and b in evaluable}
    if not usable:
        nominal = ", ".join(NOMINAL_SIMULATIONS)
        return ModelFrames(model, None, notes=[f"{model}: no nominal run ({nominal})"])
    keep = mine.filter(
        pl.col("benchmark").is_in(list(usable))
        | pl.col("simulation").is_in(list(NOMINAL_SIMULATIONS))
    )
    try:
        frames = frame_table(keep, onsets, fps=fps, off_track=off_track)
    except LogFormatError as error:
        return ModelFrames(model, None, notes=[f"{model}: {error}"])
    if frames.height == 0 or frames.filter(pl.col("role") == "anomalous").height == 0:
        return ModelFrames(
            model, None, notes=[f"{model}: no anomalous simulation with known failure onsets"]
        )
    lacking = sorted((set(calibration) & evaluable) - set(usable))
    notes = [f"{model}: benchmark(s) {', '.join(lacking)} left out (no calibration run)"]
    return ModelFrames(model, frames, usable, notes if lacking else [])
