"""Reading the observation logs of udacity-gym (the gym API over the current Udacity simulator).

Its ``LogObservationCallback`` (DragonBanana/udacity-gym, commit de93abb) keeps one row per
observation and writes them with pandas as ``log.csv``, the epoch-millisecond ``time`` as the
index column, beside the camera frames in ``image/`` (``image_<time:020d>.jpg``) and optional
segmentation masks in ``segmentation/``; the example scripts add ``info.json`` (the simulator's
episode events and metrics). Columns: ``time, pos_x, pos_y, pos_z, steering_angle, speed, cte,
lap, sector, next_cte, image_filename[, segmentation_filename][, predicted_steering_angle,
predicted_throttle]``.

- ``steering_angle`` is the steering already applied (the action of the previous step), in
  [-1, 1], + = right, as the Udacity simulator takes it: the contract's steering.
- ``predicted_throttle`` is the throttle of the action sent with this observation.
- ``speed`` is km/h (the gym multiplies the simulator's m/s by 3.6); recorded in km/h.
- ``cte`` is the simulator's cross-track error, recorded as it reports it.

One callback kept across ``env.reset`` calls appends the next episode to the same CSV: such a
log holds several sessions, found by the Udacity reader's rule (a step back, or a jump forward
of more than the session gap).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.errors import LogFormatError
from workbench.io.images import missing_image
from workbench.io.recording import RecordedFrame, Recording, finite
from workbench.io.udacity import session_starts

LOG_FILE = "log.csv"
IMAGE_FOLDER = "image"
REQUIRED = ("time", "steering_angle", "image_filename")
_VALUES = {"steering_angle": "steering", "speed": "speed", "cte": "cte"}
_THROTTLE = "predicted_throttle"
CONVENTIONS = {
    "steering_convention": "udacity-gym steering_angle: applied steering in [-1, 1], + = right",
    "speed_unit": "km/h (udacity-gym multiplies the simulator's m/s by 3.6)",
    "cte_convention": "the simulator's cte as udacity-gym logs it (sign not converted)",
    "throttle_source": "predicted_throttle: the throttle of the action sent with the frame",
}


def find_log(source: str | Path) -> Path:
    """``DIR`` (holding ``log.csv``) or the ``log.csv`` itself -> the CSV path."""
    path = Path(source)
    if path.is_dir():
        path = path / LOG_FILE
    if not path.is_file():
        raise LogFormatError(
            f"{path}: no udacity-gym log here (expected {LOG_FILE} beside an {IMAGE_FOLDER}/ "
            "folder, as LogObservationCallback writes them)"
        )
    return path


def _info(folder: Path) -> dict[str, Any]:
    info = folder / "info.json"
    if not info.exists():
        return {}
    try:
        parsed = json.loads(info.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise LogFormatError(f"{info}: not a JSON file ({error})") from None
    return parsed if isinstance(parsed, dict) else {"info": parsed}


def _frame(row: dict[str, str], line: int, csv_path: Path, images: Path) -> RecordedFrame:
    where = f"{csv_path}: line {line}"
    stamp = row["time"].strip()
    try:
        millis = int(stamp)
    except ValueError:
        raise LogFormatError(
            f"{where}: 'time': expected epoch milliseconds (an integer), got {stamp!r}"
        ) from None
    values = {
        key: finite(row[column], where, column)
        for column, key in _VALUES.items()
        if (row.get(column) or "").strip()
    }
    if abs(values["steering"]) > 1.0 + 1e-9:
        raise LogFormatError(f"{where}: steering_angle {values['steering']} outside [-1, 1]")
    if (row.get(_THROTTLE) or "").strip():
        values["throttle"] = finite(row[_THROTTLE], where, _THROTTLE)
    name = row["image_filename"].strip()
    image = images / name
    if not image.is_file():
        raise LogFormatError(missing_image(where, name, images))
    return RecordedFrame(
        where=where,
        t_ns=millis * 1_000_000,
        image=image,
        image_name=name,
        values=values,
        line=line,
    )


def read_udacity_gym(source: str | Path) -> Recording:
    """Parse a udacity-gym log folder (see the module docstring for what it accepts).

    Raises:
        LogFormatError: no ``log.csv``, a missing column or image, a value that is not a
            finite number (names the file and line).
    """
    csv_path = find_log(source)
    folder = csv_path.parent
    try:
        with open(csv_path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.DictReader(handle)
            header = [name.strip() for name in reader.fieldnames or []]
            missing = [name for name in REQUIRED if name not in header]
            if missing:
                raise LogFormatError(
                    f"{csv_path}: line 1: missing column(s) {', '.join(missing)} of a udacity-gym "
                    f"log (found: {', '.join(header) or 'no header'})"
                )
            rows = [
                ({k.strip(): v for k, v in row.items() if k}, reader.line_num) for row in reader
            ]
    except UnicodeDecodeError as error:
        raise LogFormatError(f"{csv_path}: not a text CSV file ({error})") from None
    if not rows:
        raise LogFormatError(f"{csv_path}: header only, no rows")
    images = folder / IMAGE_FOLDER
    frames = [_frame(row, line, csv_path, images) for row, line in rows]
    masks = sum(1 for row, _ in rows if (row.get("segmentation_filename") or "").strip())
    extra = {
        **CONVENTIONS,
        "format": "udacity-gym LogObservationCallback log.csv (commit de93abb)",
        "csv_file": csv_path.name,
        "segmentation_masks": masks,
        "info_json": _info(folder),
    }
    return Recording(
        source=folder,
        origin="udacity-gym",
        simulator="udacity",
        name=folder.resolve().name,
        frames=frames,
        inputs=[csv_path, *(f.image for f in frames if isinstance(f.image, Path))],
        timestamp_source="time column (epoch ms)",
        extra=extra,
    )


@dataclass(frozen=True)
class _CsvLines:
    """What the Udacity reader's session rule names in its errors: the CSV and its rows."""

    csv_path: Path
    rows: list[RecordedFrame]


def gym_sessions(recording: Recording, gap_s: float) -> list[int]:
    """Frames where a session starts, by :func:`workbench.io.udacity.session_starts`."""
    csv_path = recording.source / str(recording.extra["csv_file"])
    view: Any = _CsvLines(csv_path, recording.frames)
    times = [frame.t_ns for frame in recording.frames]
    return session_starts(view, times, recording.timestamp_source, gap_s)
