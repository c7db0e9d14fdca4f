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
import math
import os
import re
import statistics
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path

from workbench.errors import LogFormatError, SettingError, no_such
from workbench.io import channels
from workbench.io.images import check_image_bytes, image_size, missing_image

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
    skipped_lines: list[int] = field(default_factory=list)  # CSV lines of ``skipped_images``
    first_row: dict[str, str] = field(default_factory=dict)

    def session(self, start: int, end: int) -> UdacityLog:
        """The rows ``start:end`` as a log of their own (one recording session), with the
        skipped images of its lines: those from its first row (the first session: from the
        start of the file) up to the next session's first row (the last: to the end), so that
        every skipped line is counted in exactly one session."""
        rows = self.rows[start:end]
        first = rows[0].line if start > 0 else 0
        last = self.rows[end].line if end < len(self.rows) else math.inf
        skipped = [
            (name, line)
            for name, line in zip(self.skipped_images, self.skipped_lines, strict=True)
            if first <= line < last
        ]
        return replace(
            self,
            rows=rows,
            t_ns=[],
            skipped_images=[name for name, _ in skipped],
            skipped_lines=[line for _, line in skipped],
        )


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
        raise LogFormatError(no_such(source, "file or folder"))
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


def _refuse_other_delimiter(csv_path: Path, first_row: list[str]) -> None:
    """A CSV written with ``;`` (a spreadsheet in a locale with decimal commas) reads as one
    field per line; say so instead of "unknown columns"."""
    if len(first_row) == 1:
        for delimiter in (";", "\t", "|"):
            if first_row[0].count(delimiter) >= 2:
                shown = "tab" if delimiter == "\t" else f"'{delimiter}'"
                raise LogFormatError(
                    f"{csv_path}: line 1: the fields are separated by {shown}, expected commas "
                    "(a spreadsheet's export in a locale with decimal commas?); save it as a "
                    "comma-separated CSV"
                )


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
    _refuse_other_delimiter(csv_path, numbered[0][1])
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
                    missing_image(where, name, folder / "IMG", folder / name)
                    + " (use --skip-missing-images to ingest the frames that exist)"
                )
            log.skipped_images.append(name)
            log.skipped_lines.append(line)
            continue
        log.rows.append(
            UdacityRow(line=line, image=image, image_name=name, values=values, crashed=crashed)
        )
    if not log.rows:
        raise LogFormatError(
            f"{csv_path}: none of the {len(body)} rows has an image in {folder / 'IMG'}"
        )
    return log


DEFAULT_SESSION_GAP_S = 10.0
"""A forward jump of more than this many seconds between two frames starts a new session."""


def absolute_timestamps(log: UdacityLog, fps: float | None) -> tuple[list[int], str]:
    """Timestamps (ns, on the clock of their source) of every row, and where they came from:
    image names first, then the ``time`` column, then ``fps`` (not yet checked for order)."""
    from_names = [timestamp_from_name(row.image_name) for row in log.rows]
    if all(t is not None for t in from_names):
        return [int(t) for t in from_names if t is not None], "image file names"
    if all("time" in row.values for row in log.rows):
        seconds = [row.values["time"] for row in log.rows]
        absolute: list[int] = []
        start = 0
        while start < len(seconds):  # spread the frames of each whole second evenly
            end = start
            while end < len(seconds) and seconds[end] == seconds[start]:
                end += 1
            count = end - start
            absolute.extend(int(round((seconds[start] + j / count) * 1e9)) for j in range(count))
            start = end
        return absolute, "time column"
    if fps is not None:
        if not math.isfinite(fps) or fps <= 0:
            raise SettingError("fps", f"{{fps}} must be a finite positive number, got {fps}")
        return [int(round(i * 1e9 / fps)) for i in range(len(log.rows))], f"--fps {fps:g}"
    raise SettingError(
        "fps",
        f"{log.csv_path}: the image names carry no timestamp and there is no 'time' column; "
        "give the frame rate with {fps}",
    )


def session_starts(
    log: UdacityLog, absolute: list[int], source: str, gap_s: float = DEFAULT_SESSION_GAP_S
) -> list[int]:
    """Rows where a recording session starts: the first, and each whose timestamp goes back or
    jumps forward by more than ``gap_s`` seconds (a CSV the simulator appended a second
    recording to). Within a session timestamps must strictly increase.

    Raises:
        LogFormatError: two consecutive frames with the same timestamp (names both lines).
    """
    period = _frame_period_ns(absolute)
    starts = [0]
    for i in range(1, len(absolute)):
        step = absolute[i] - absolute[i - 1]
        if step == 0:
            raise _order_error(log, i, source, "does not increase after")
        if step < 0 and -step < period:
            raise _order_error(
                log,
                i,
                source,
                "does not increase after",
                f", {-step / 1e9:.3f} s earlier: less than a frame period "
                f"({period / 1e9:.3f} s), so a frame out of order, not a new recording session",
            )
        if step < 0 or step > gap_s * 1e9:
            starts.append(i)
    return starts


def _frame_period_ns(absolute: list[int]) -> float:
    """The median forward step between consecutive frames (0 without one): a step back
    shorter than this is a frame out of order, not a second recording session."""
    steps = [b - a for a, b in zip(absolute, absolute[1:], strict=False) if b > a]
    return float(statistics.median(steps)) if steps else 0.0


def vanished_sessions(
    log: UdacityLog, gap_s: float = DEFAULT_SESSION_GAP_S
) -> list[tuple[int, int]]:
    """(first, last) CSV lines of each recording session whose images are all missing (skipped
    with ``--skip-missing-images``), found from the timestamps of the image names of every
    line, kept or skipped; empty when the names carry no timestamps."""
    named = [(row.line, timestamp_from_name(row.image_name), True) for row in log.rows]
    named += [
        (line, timestamp_from_name(name), False)
        for name, line in zip(log.skipped_images, log.skipped_lines, strict=True)
    ]
    if not log.skipped_lines or any(t is None for _, t, _ in named):
        return []
    named.sort()
    times = [int(t) for _, t, _ in named if t is not None]
    period = _frame_period_ns(times)
    groups: list[list[tuple[int, bool]]] = [[]]
    for i, (line, _t, kept) in enumerate(named):
        step = times[i] - times[i - 1] if i else 0
        if i and ((step < 0 and -step >= period) or step > gap_s * 1e9):
            groups.append([])
        groups[-1].append((line, kept))
    return [(g[0][0], g[-1][0]) for g in groups if not any(kept for _, kept in g)]


def _order_error(
    log: UdacityLog, i: int, source: str, what: str, detail: str = "", hint: str = ""
) -> LogFormatError:
    row, previous = log.rows[i], log.rows[i - 1]
    return LogFormatError(
        f"{log.csv_path}: line {row.line}: timestamp from the {source} ({row.image_name}) "
        f"{what} line {previous.line} ({previous.image_name}){detail}; expected frames in time "
        f"order{hint}"
    )


def frame_timestamps(
    log: UdacityLog, fps: float | None, session_gap_s: float = DEFAULT_SESSION_GAP_S
) -> tuple[list[int], str]:
    """Timestamps (ns since the first frame) of every row of a one-session log, and where they
    came from (see :func:`absolute_timestamps`).

    Raises:
        LogFormatError: timestamps that do not increase, or a second recording session (a step
            back, or a jump forward of more than ``session_gap_s``): names its first line and
            suggests ``--split-sessions``.
    """
    absolute, source = absolute_timestamps(log, fps)
    starts = session_starts(log, absolute, source, session_gap_s)
    if len(starts) > 1:
        i = starts[1]
        line = log.rows[i].line
        step = (absolute[i] - absolute[i - 1]) / 1e9
        hint = (
            f"; a second recording session seems to start at line {line}: pass "
            "--split-sessions to write one log per session"
        )
        if step < 0:
            raise _order_error(
                log, i, source, "does not increase after", f", {-step:.3f} s earlier", hint
            )
        raise _order_error(
            log,
            i,
            source,
            "jumps forward after",
            f" by {step:.1f} s, more than --session-gap {session_gap_s:g} s",
            hint + ", or a larger --session-gap to keep one log",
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


class FrameSizeCheck:
    """Every frame of a log must have the size of the first: a smaller image in a recording
    (a stray thumbnail) would otherwise fail much later, in ``score``, naming no frame."""

    def __init__(self, log: UdacityLog) -> None:
        self.log = log
        self.size: tuple[int, int] | None = None
        self.first: UdacityRow | None = None

    def __call__(self, row: UdacityRow, data: bytes) -> None:
        size = image_size(data)
        if size is None:
            return
        if self.size is None:
            self.size, self.first = size, row
            return
        if size != self.size:
            assert self.first is not None
            raise LogFormatError(
                f"{self.log.csv_path}: line {row.line}: image {row.image_name} is "
                f"{size[0]}x{size[1]} pixels, but the recording's frames are "
                f"{self.size[0]}x{self.size[1]} (line {self.first.line}, "
                f"{self.first.image_name}); every frame of a log must have the same size"
            )
