"""Reading ``driving_log.csv`` logs of the Udacity simulator and its research forks.

Three CSV variants are recognised from the header (column names are normalised: lower case,
spaces to ``_``; ``steering_angle`` is ``steering``):

- ``original``: ``center,left,right,steering,throttle,brake,speed`` (also headerless);
- ``icse20``: the 16 columns of the ICSE'20 misbehaviour-prediction package
  (``FrameId, Self Driving Model, ..., Crashed, center, Tot OBEs, Tot Crashes``);
- ``uq21``: the 21 columns of the ICST'24 package (``frameId, model, ..., cte, steering_angle,
  ..., crashed, distance, time, ang_diff, center, ...``).

Image paths may be absolute paths of another machine, relative paths or Windows paths: each is
resolved by its file name inside the log's ``IMG/`` folder (or relative to the CSV). Timestamps
come from the image file names when they carry one, else from the ``time`` column (whole
seconds; the frames of each second are spread evenly), else from a frame rate given by the
caller.
"""

from __future__ import annotations

import calendar
import csv
import os
import re
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from workbench.errors import LogFormatError, UsageError
from workbench.io import channels

ORIGINAL = ("center", "left", "right", "steering", "throttle", "brake", "speed")
ICSE20 = (
    "frame_id", "self_driving_model", "anomaly_detector", "threshold", "track_name", "lap_number",
    "check_point", "loss", "steering", "throttle", "brake", "speed", "crashed", "center",
    "tot_obes", "tot_crashes",
)  # fmt: skip
UQ21 = (
    "frame_id", "model", "anomaly_detector", "threshold", "sim_name", "lap", "waypoint", "loss",
    "uncertainty", "cte", "steering", "throttle", "speed", "brake", "crashed", "distance", "time",
    "ang_diff", "center", "tot_obes", "tot_crashes",
)  # fmt: skip
VARIANTS: dict[str, tuple[str, ...]] = {"original": ORIGINAL, "icse20": ICSE20, "uq21": UQ21}

# Spellings of the same column across forks, after lower-casing and spaces -> "_".
_SYNONYMS = {
    "frameid": "frame_id",
    "steering_angle": "steering",
    "tot_obes": "tot_obes",
    "tot_crashes": "tot_crashes",
}
_FLOAT_COLUMNS = ("steering", "throttle", "brake", "speed", "cte", "time")
SCALAR_TOPICS = {
    "steering": channels.STEERING,
    "throttle": channels.THROTTLE,
    "brake": channels.BRAKE,
    "speed": channels.SPEED,
    "cte": channels.CTE,
}
"""Numeric columns that become scalar channels of the simulation log (where a variant has them)."""
_NAME_TIMESTAMP = re.compile(r"(\d{4})_(\d{2})_(\d{2})_(\d{2})_(\d{2})_(\d{2})_(\d{3})")
_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def normalise_column(name: str) -> str:
    """``'Steering Angle'`` -> ``'steering'``; ``'FrameId'`` -> ``'frame_id'``."""
    key = re.sub(r"\s+", "_", name.strip().lower())
    return _SYNONYMS.get(key, key)


@dataclass(frozen=True)
class UdacityRow:
    """One frame of a Udacity log, with its image resolved (``image`` None when missing)."""

    line: int  # 1-based line of the CSV
    image: Path | None
    image_name: str
    values: dict[str, float]  # steering, throttle, brake, speed, cte, time where present
    crashed: bool | None


@dataclass
class UdacityLog:
    """A parsed ``driving_log.csv``: the variant, the rows, and what was skipped."""

    csv_path: Path
    folder: Path
    variant: str
    header: bool
    columns: tuple[str, ...]
    rows: list[UdacityRow]
    t_ns: list[int] = field(default_factory=list)
    timestamp_source: str = ""
    skipped_images: list[str] = field(default_factory=list)
    first_row: dict[str, str] = field(default_factory=dict)


def find_csv(source: str | Path) -> Path:
    """``DIR`` (holding ``driving_log.csv``) or the CSV itself -> the CSV path."""
    source = Path(source)
    if source.is_dir():
        candidate = source / "driving_log.csv"
        if candidate.exists():
            return candidate
        csvs = sorted(source.glob("*.csv"))
        if len(csvs) == 1:
            return csvs[0]
        found = ", ".join(p.name for p in csvs) or "none"
        raise LogFormatError(
            f"{source}: expected a driving_log.csv in this folder (CSV files found: {found})"
        )
    if not source.exists():
        raise LogFormatError(f"{source}: no such file or folder")
    return source


def detect_variant(first_row: list[str], where: str) -> tuple[str, bool, tuple[str, ...]]:
    """(variant, has_header, normalised columns) from the first CSV row."""
    normalised = tuple(normalise_column(c) for c in first_row)
    known = {c for cols in VARIANTS.values() for c in cols}
    looks_like_header = any(c in known for c in normalised) and not any(
        c.strip().lower().endswith(_IMAGE_SUFFIXES) for c in first_row
    )
    if not looks_like_header:
        if len(first_row) == len(ORIGINAL) and first_row[0].strip().lower().endswith(
            _IMAGE_SUFFIXES
        ):
            return "original", False, ORIGINAL
        raise LogFormatError(
            f"{where}: line 1: no header and not the 7-column headerless form "
            f"({','.join(ORIGINAL)}); found {len(first_row)} fields"
        )
    for name, columns in VARIANTS.items():
        if set(normalised) == set(columns):
            return name, True, normalised
    # Name what is wrong against the closest variant.
    best = max(VARIANTS, key=lambda v: len(set(normalised) & set(VARIANTS[v])))
    unknown = sorted(set(normalised) - set(VARIANTS[best]))
    missing = sorted(set(VARIANTS[best]) - set(normalised))
    raise LogFormatError(
        f"{where}: line 1: header matches no known driving_log.csv variant; closest is '{best}' "
        f"(unknown columns: {', '.join(unknown) or 'none'}; "
        f"missing: {', '.join(missing) or 'none'}). "
        f"Known variants: {', '.join(f'{k} ({len(v)} columns)' for k, v in VARIANTS.items())}"
    )


def image_index(folder: Path) -> dict[str, Path]:
    """File name -> path of every file in ``folder/IMG`` (one listing instead of a stat per row)."""
    img = folder / "IMG"
    if not img.is_dir():
        return {}
    return {entry.name: Path(entry.path) for entry in os.scandir(img) if entry.is_file()}


def resolve_image(
    recorded: str, folder: Path, csv_path: Path, index: dict[str, Path] | None = None
) -> tuple[Path | None, str]:
    """Find an image recorded as ``recorded`` (any OS's path) by its file name in ``IMG/``,
    else by the recorded path relative to the CSV, else beside the CSV."""
    name = re.split(r"[\\/]", recorded.strip())[-1]
    index = image_index(folder) if index is None else index
    if name in index:
        return index[name], name
    relative = recorded.strip().replace("\\", "/")
    candidates = [folder / name]
    if relative and not relative.startswith("/") and not re.match(r"^[A-Za-z]:", relative):
        candidates.insert(0, csv_path.parent / relative)
    for candidate in candidates:
        if candidate.is_file():
            return candidate, name
    return None, name


def timestamp_from_name(name: str) -> int | None:
    """``center_2016_12_01_13_30_48_287.jpg`` -> ns since the epoch (read as UTC), or None."""
    match = _NAME_TIMESTAMP.search(name)
    if not match:
        return None
    year, month, day, hour, minute, second, milli = (int(g) for g in match.groups())
    try:
        moment = datetime(year, month, day, hour, minute, second)
    except ValueError:
        return None
    # UTC arithmetic: only differences matter, and they must not depend on the local zone.
    return (calendar.timegm(moment.timetuple()) * 1000 + milli) * 1_000_000


def _parse_bool(text: str, where: str) -> bool:
    value = text.strip().lower()
    if value in ("1", "true", "1.0", "yes"):
        return True
    if value in ("0", "false", "0.0", "no", ""):
        return False
    raise LogFormatError(f"{where}: expected 0/1 or true/false for 'crashed', got {text!r}")


def read_udacity_log(source: str | Path, *, skip_missing_images: bool = False) -> UdacityLog:
    """Parse a Udacity ``driving_log.csv`` (see the module docstring for what it accepts)."""
    csv_path = find_csv(source)
    folder = csv_path.parent
    try:
        with open(csv_path, newline="", encoding="utf-8-sig") as handle:
            lines = [row for row in csv.reader(handle)]
    except UnicodeDecodeError as error:
        raise LogFormatError(f"{csv_path}: not a text CSV file ({error})") from None
    except OSError as error:
        raise LogFormatError(f"{csv_path}: cannot read ({error.strerror})") from None
    numbered = [(i + 1, row) for i, row in enumerate(lines) if any(cell.strip() for cell in row)]
    if not numbered:
        raise LogFormatError(f"{csv_path}: empty CSV, expected a header and at least one row")
    variant, header, columns = detect_variant(numbered[0][1], str(csv_path))
    body = numbered[1:] if header else numbered
    if not body:
        raise LogFormatError(f"{csv_path}: header only, no rows")
    index = {name: i for i, name in enumerate(columns)}
    images = image_index(folder)
    log = UdacityLog(
        csv_path=csv_path, folder=folder, variant=variant, header=header, columns=columns, rows=[]
    )
    log.first_row = dict(zip(columns, (c.strip() for c in body[0][1]), strict=False))
    for line, row in body:
        where = f"{csv_path}: line {line}"
        if len(row) != len(columns):
            raise LogFormatError(
                f"{where}: expected {len(columns)} fields ({variant} variant), found {len(row)}"
            )
        values: dict[str, float] = {}
        for name in _FLOAT_COLUMNS:
            if name in index:
                text = row[index[name]].strip()
                try:
                    values[name] = float(text)
                except ValueError:
                    raise LogFormatError(
                        f"{where}: column '{name}': expected a number, got {text!r}"
                    ) from None
                if values[name] != values[name] or abs(values[name]) == float("inf"):
                    raise LogFormatError(f"{where}: column '{name}': value {text!r} is not finite")
        if abs(values.get("steering", 0.0)) > 1.0 + 1e-9:
            raise LogFormatError(f"{where}: steering {values['steering']} outside [-1, 1]")
        crashed = _parse_bool(row[index["crashed"]], where) if "crashed" in index else None
        image, name = resolve_image(row[index["center"]], folder, csv_path, images)
        if image is None:
            if not skip_missing_images:
                raise LogFormatError(
                    f"{where}: image '{name}' not found in {folder / 'IMG'} "
                    "(use --skip-missing-images to ingest the frames that exist)"
                )
            log.skipped_images.append(name)
            continue
        log.rows.append(
            UdacityRow(line=line, image=image, image_name=name, values=values, crashed=crashed)
        )
    if not log.rows:
        raise LogFormatError(
            f"{csv_path}: none of the {len(body)} rows has an image in {folder / 'IMG'}"
        )
    return log


def frame_timestamps(log: UdacityLog, fps: float | None) -> tuple[list[int], str]:
    """Timestamps (ns since the first frame) of every row, and where they came from.

    Image names first, then the ``time`` column, then ``fps``; timestamps must strictly increase.
    """
    from_names = [timestamp_from_name(row.image_name) for row in log.rows]
    if all(t is not None for t in from_names):
        absolute = [int(t) for t in from_names if t is not None]
        source = "image file names"
    elif all("time" in row.values for row in log.rows):
        seconds = [row.values["time"] for row in log.rows]
        absolute = []
        start = 0
        while start < len(seconds):  # spread the frames of each whole second evenly
            end = start
            while end < len(seconds) and seconds[end] == seconds[start]:
                end += 1
            count = end - start
            absolute.extend(int(round((seconds[start] + j / count) * 1e9)) for j in range(count))
            start = end
        source = "time column"
    elif fps is not None:
        if fps <= 0:
            raise UsageError(f"--fps must be positive, got {fps}")
        absolute = [int(round(i * 1e9 / fps)) for i in range(len(log.rows))]
        source = f"--fps {fps:g}"
    else:
        raise UsageError(
            f"{log.csv_path}: the image names carry no timestamp and there is no 'time' column; "
            "give the frame rate with --fps"
        )
    for i in range(1, len(absolute)):
        if absolute[i] <= absolute[i - 1]:
            row, previous = log.rows[i], log.rows[i - 1]
            raise LogFormatError(
                f"{log.csv_path}: line {row.line}: timestamp from the {source} "
                f"({row.image_name}) does not increase after line {previous.line} "
                f"({previous.image_name}); "
                "expected frames in time order"
            )
    first = absolute[0]
    return [t - first for t in absolute], source


def read_image(log: UdacityLog, row: UdacityRow) -> bytes:
    """The image file of ``row`` as recorded, after a cheap check that it is a JPEG or PNG.

    Raises:
        LogFormatError: the file cannot be read or is not an image (names the CSV line).
    """
    assert row.image is not None
    try:
        data = row.image.read_bytes()
    except OSError as error:
        raise LogFormatError(
            f"{log.csv_path}: line {row.line}: cannot read image {row.image} ({error.strerror})"
        ) from None
    check_image_bytes(data, f"{log.csv_path}: line {row.line}: image {row.image_name}")
    return data


def image_format(data: bytes) -> str:
    """``png`` or ``jpeg`` from the magic bytes (of an image :func:`check_image_bytes` passed)."""
    return "png" if data[:4] == b"\x89PNG" else "jpeg"


def check_image_bytes(data: bytes, where: str) -> None:
    """Cheap check that a file is a JPEG or PNG (decoding every frame would halve throughput)."""
    if data[:3] == b"\xff\xd8\xff":
        if b"\xff\xd9" not in data[-64:]:
            raise LogFormatError(f"{where}: truncated JPEG (no end-of-image marker)")
        return
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return
    kind = "empty file" if not data else f"starts with {data[:4]!r}"
    raise LogFormatError(f"{where}: not a JPEG or PNG image ({kind})")
