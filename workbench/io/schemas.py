"""The JSON Schemas of ``schemas/``: loading, and validation of messages and metadata.

The files in ``schemas/`` at the repository root are the single source of truth; the writer
embeds their bytes in every log and the reader validates against them. An installed wheel carries
them as package data (found by :func:`workbench.resources.schemas_dir`).
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

from workbench.errors import SchemaError
from workbench.resources import schemas_dir

SCHEMA_DIR = schemas_dir()


@cache
def schema_bytes(name: str) -> bytes:
    """The exact bytes of ``schemas/<name>.json`` (what the writer embeds)."""
    path = SCHEMA_DIR / f"{name}.json"
    try:
        return path.read_bytes()
    except FileNotFoundError:
        known = sorted(p.stem for p in SCHEMA_DIR.glob("*.json"))
        raise SchemaError(
            f"no JSON Schema '{name}' in {SCHEMA_DIR} (known: {', '.join(known)})"
        ) from None


@cache
def schema(name: str) -> dict[str, Any]:
    """The parsed JSON Schema ``name``."""
    return json.loads(schema_bytes(name))


@cache
def _validator(name: str) -> Any:
    import jsonschema

    return jsonschema.Draft202012Validator(schema(name))


def _fast_ok(name: str, obj: Any) -> bool:
    """Cheap structural checks for the per-message schemas (reading a log validates every
    message; the full validator runs only to explain a failure)."""
    if not isinstance(obj, dict):
        return False
    value = obj.get("value")
    if name == "workbench.Scalar":
        return len(obj) == 1 and isinstance(value, (int, float)) and not isinstance(value, bool)
    if name == "workbench.Flag":
        return len(obj) == 1 and isinstance(value, bool)
    if name == "workbench.Score":
        return (
            isinstance(value, (int, float))
            and not isinstance(value, bool)
            and value >= 0
            and all(isinstance(v, (int, float, bool, str)) for v in obj.values())
            and (
                "n_samples" not in obj
                or (isinstance(obj["n_samples"], int) and obj["n_samples"] >= 1)
            )
            and all(obj.get(k, 0) >= 0 for k in ("variance", "std"))
        )
    return False


def validate(name: str, obj: Any, where: str) -> None:
    """Raise :class:`SchemaError` naming ``where`` when ``obj`` does not match schema ``name``."""
    if _fast_ok(name, obj):
        return
    errors = sorted(_validator(name).iter_errors(obj), key=lambda e: list(e.path))
    if errors:
        first = errors[0]
        at = "/".join(str(p) for p in first.path) or "(root)"
        raise SchemaError(f"{where}: does not match {name} at {at}: {first.message}")


# Earlier versions of a schema's properties whose logs stay readable: the contract only widened
# since, so every message valid under them is valid under the current file.
EARLIER_PROPERTIES: dict[str, tuple[dict[str, Any], ...]] = {
    # before the camera, lens, road and timing faults: condition names without underscores
    "workbench.Condition": (
        {
            "name": {"type": "string", "pattern": "^[a-z]+(\\+[a-z]+)*$"},
            "intensity": {"type": "number", "minimum": 0, "maximum": 1},
        },
    ),
}


def check_embedded(name: str, data: bytes, where: str) -> None:
    """A log's embedded schema must be the one in ``schemas/`` (modulo formatting), or an
    earlier version of it that the current one only widens (:data:`EARLIER_PROPERTIES`)."""
    try:
        embedded = json.loads(data)
    except ValueError:
        raise SchemaError(f"{where}: embedded schema '{name}' is not valid JSON") from None
    properties = embedded.get("properties")
    if properties in EARLIER_PROPERTIES.get(name, ()):
        return
    if properties != schema(name).get("properties"):
        raise SchemaError(
            f"{where}: embedded schema '{name}' differs from schemas/{name}.json "
            "(a log written by another tool or an incompatible workbench version)"
        )
