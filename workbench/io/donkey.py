"""Reading Donkey Car tubs (the v2 datastore of donkeycar 5.x: ``donkeycar/parts/tub_v2.py``
and ``datastore_v2.py``), as plain JSON lines, without the donkeycar package.

A tub folder holds ``manifest.json`` (five JSON lines: the record keys, their types, user
metadata, manifest metadata with the sessions, and the catalog metadata ``{"paths",
"current_index", "max_len", "deleted_indexes"}``), the catalogs it lists (``catalog_N.catalog``,
one JSON record per line, each beside its ``catalog_N.catalog_manifest``) and ``images/``
(``<index>_cam_image_array_.jpg``). Every record carries ``_index``, ``_timestamp_ms`` and
``_session_id``. Deleted records stay on disk, listed in ``deleted_indexes``: they are skipped.

The steering applied is what donkeycar's ``DriveMode`` part chooses from ``user/mode``:
``user/angle`` in ``user`` mode, ``pilot/angle`` in ``local_angle`` and ``local`` (recorded with
``RECORD_DURING_AI``); throttle likewise (``user/throttle`` except in ``local``). Angles are in
[-1, 1], + = right, as the contract. ``pos/cte`` and ``pos/speed`` (gym-donkeycar's simulator,
``SIM_RECORD_LOCATION``) become ``/track/cte`` and ``/vehicle/speed`` as recorded.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from workbench.errors import LogFormatError
from workbench.io.images import missing_image
from workbench.io.recording import RecordedFrame, Recording, finite

MANIFEST = "manifest.json"
IMAGES = "images"
CAMERA_KEY = "cam/image_array"
# user/mode -> (steering key, throttle key) of the values donkeycar's DriveMode applies
_APPLIED = {
    "user": ("user/angle", "user/throttle"),
    "local_angle": ("pilot/angle", "user/throttle"),
    "local": ("pilot/angle", "pilot/throttle"),
}
CONVENTIONS = {
    "steering_convention": "donkeycar angle in [-1, 1], + = right (as the contract)",
    "steering_source": "user/mode: user -> user/angle, local_angle and local -> pilot/angle",
    "throttle_source": "user/mode: local -> pilot/throttle (before AI_THROTTLE_MULT), "
    "else user/throttle",
    "speed_unit": "pos/speed as the tub records it (gym-donkeycar's simulator speed)",
    "cte_convention": "pos/cte as the tub records it (sign not converted)",
}


def _json_line(text: str, where: str) -> Any:
    try:
        return json.loads(text)
    except ValueError as error:
        raise LogFormatError(f"{where}: not a JSON line ({error})") from None


def read_manifest(tub: Path) -> tuple[list[str], list[str], dict[str, Any], dict[str, Any]]:
    """(inputs, types, manifest metadata, catalog metadata) of a tub's ``manifest.json``."""
    path = tub / MANIFEST
    if not path.is_file():
        raise LogFormatError(f"{tub}: not a Donkey Car tub (no {MANIFEST})")
    lines = path.read_text(encoding="utf-8").splitlines()
    if len(lines) < 5:
        raise LogFormatError(
            f"{path}: expected five JSON lines (inputs, types, metadata, manifest metadata, "
            f"catalog metadata), found {len(lines)}"
        )
    inputs, types, _user, manifest, catalogs = (
        _json_line(line, f"{path}: line {i + 1}") for i, line in enumerate(lines[:5])
    )
    for key in ("paths", "deleted_indexes"):
        if not isinstance(catalogs, dict) or key not in catalogs:
            raise LogFormatError(f"{path}: line 5: catalog metadata without '{key}'")
    return inputs, types, manifest, catalogs


def _camera_key(inputs: list[str], types: list[str], path: Path) -> str:
    images = [name for name, kind in zip(inputs, types, strict=False) if kind == "image_array"]
    if CAMERA_KEY in images:
        return CAMERA_KEY
    if not images:
        raise LogFormatError(f"{path}: line 1: the tub records no image_array input ({inputs})")
    return images[0]


def _applied(record: dict[str, Any], where: str) -> dict[str, float]:
    mode = record.get("user/mode", "user")
    if mode not in _APPLIED:
        raise LogFormatError(f"{where}: user/mode {mode!r}; expected one of {', '.join(_APPLIED)}")
    angle_key, throttle_key = _APPLIED[mode]
    if angle_key not in record:
        raise LogFormatError(
            f"{where}: user/mode '{mode}' applies {angle_key}, which the record lacks "
            "(recorded without RECORD_DURING_AI?): the steering applied is unknown"
        )
    values = {"steering": finite(record[angle_key], where, angle_key)}
    if abs(values["steering"]) > 1.0 + 1e-9:
        raise LogFormatError(f"{where}: {angle_key} {values['steering']} outside [-1, 1]")
    if throttle_key in record:
        values["throttle"] = finite(record[throttle_key], where, throttle_key)
    for key, name in (("pos/speed", "speed"), ("pos/cte", "cte")):
        if record.get(key) is not None:
            values[name] = finite(record[key], where, key)
    return values


def _frame(record: Any, where: str, camera: str, images: Path) -> RecordedFrame:
    if not isinstance(record, dict):
        raise LogFormatError(f"{where}: expected a JSON object, got {type(record).__name__}")
    for key in ("_index", "_timestamp_ms", "_session_id", camera):
        if key not in record:
            raise LogFormatError(f"{where}: record without '{key}'")
    name = str(record[camera])
    image = images / name
    if not image.is_file():
        raise LogFormatError(missing_image(where, name, images))
    return RecordedFrame(
        where=f"{where} (record {record['_index']})",
        t_ns=int(record["_timestamp_ms"]) * 1_000_000,
        image=image,
        image_name=name,
        values=_applied(record, where),
        session=str(record["_session_id"]),
    )


def read_tub(source: str | Path) -> Recording:
    """Parse a Donkey Car tub folder (see the module docstring); deleted records are skipped.

    Raises:
        LogFormatError: no manifest, a catalog or image missing, a record without the keys
            the contract needs (names the catalog file and line).
    """
    tub = Path(source)
    if tub.name == MANIFEST:
        tub = tub.parent
    inputs, types, manifest, catalogs = read_manifest(tub)
    camera = _camera_key(inputs, types, tub / MANIFEST)
    deleted = {int(i) for i in catalogs["deleted_indexes"]}
    frames: list[RecordedFrame] = []
    files = [tub / MANIFEST]
    skipped = 0
    for name in catalogs["paths"]:
        catalog = tub / name
        if not catalog.is_file():
            raise LogFormatError(f"{tub / MANIFEST}: line 5: lists {name}, which is missing")
        files.append(catalog)
        for number, line in enumerate(catalog.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            where = f"{catalog}: line {number}"
            record = _json_line(line, where)
            if isinstance(record, dict) and record.get("_index") in deleted:
                skipped += 1
                continue
            frames.append(_frame(record, where, camera, tub / IMAGES))
    if not frames:
        raise LogFormatError(f"{tub}: the tub holds no record that is not deleted")
    extra = {
        **CONVENTIONS,
        "format": "donkeycar tub v2 (datastore_v2, donkeycar 5.x)",
        "camera_key": camera,
        "deleted_records": skipped,
        "tub_sessions": (manifest.get("sessions") or {}).get("all_full_ids", []),
    }
    return Recording(
        source=tub,
        origin="donkey-tub",
        simulator="donkeycar",
        name=tub.resolve().name,
        frames=frames,
        inputs=files + [f.image for f in frames if isinstance(f.image, Path)],
        timestamp_source="_timestamp_ms",
        extra=extra,
    )


def tub_sessions(recording: Recording) -> list[int]:
    """Frames where a session starts: the first, and each whose ``_session_id`` differs from
    the frame before."""
    frames = recording.frames
    return [0] + [i for i in range(1, len(frames)) if frames[i].session != frames[i - 1].session]
