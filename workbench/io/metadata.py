"""The metadata records of a simulation log, as frozen dataclasses.

MCAP metadata values are strings; string fields are stored as they are (readable in Foxglove)
and every other field as JSON text. ``schemas/workbench.SimulationMetadata.json`` says which is
which.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

from workbench import __version__
from workbench.contract import ROLES
from workbench.errors import ConfigError, SchemaError
from workbench.io import schemas
from workbench.io.channels import SCORER_METADATA_PREFIX


@dataclass(frozen=True)
class SimulationInfo:
    """Who, what and where of one simulation (the ``simulation`` metadata record)."""

    name: str
    benchmark: str
    role: str
    origin: str
    simulator: str = ""
    track: str = ""
    condition: str = ""
    driving_model: str = ""
    driving_model_sha256: str = ""
    seed: int | None = None
    fps: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    workbench_version: str = __version__

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("simulation name must not be empty")
        if not self.benchmark:
            raise ConfigError(f"simulation '{self.name}': benchmark must not be empty")
        if self.role not in ROLES:
            raise ConfigError(
                f"simulation '{self.name}': role must be one of {', '.join(ROLES)}, "
                f"got '{self.role}'"
            )

    def to_record(self) -> dict[str, str]:
        """The MCAP metadata record (string values)."""
        record = {}
        for key, value in asdict(self).items():
            record[key] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
        schemas.validate(
            "workbench.SimulationMetadata",
            decode_record(record, "workbench.SimulationMetadata"),
            "simulation metadata",
        )
        return record

    @classmethod
    def from_record(cls, record: dict[str, str], where: str) -> SimulationInfo:
        """Parse and validate a ``simulation`` metadata record read from ``where``."""
        parsed = decode_record(record, "workbench.SimulationMetadata", where)
        schemas.validate("workbench.SimulationMetadata", parsed, f"{where}: metadata 'simulation'")
        known = {k: v for k, v in parsed.items() if k in cls.__dataclass_fields__}
        try:
            return cls(**known)
        except ConfigError as error:
            raise SchemaError(f"{where}: metadata 'simulation': {error}") from None

    def replace(self, **changes: Any) -> SimulationInfo:
        """A copy with some fields changed (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)


def _is_string_field(prop: dict[str, Any]) -> bool:
    kind = prop.get("type")
    if "enum" in prop:
        return all(isinstance(v, str) for v in prop["enum"])
    return kind == "string"


def encode_record(obj: dict[str, Any]) -> dict[str, str]:
    """Any JSON-able dict -> MCAP metadata (strings kept, the rest as JSON text)."""
    return {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in obj.items()}


def decode_record(
    record: dict[str, str], schema_name: str, where: str = "metadata"
) -> dict[str, Any]:
    """MCAP metadata -> typed dict, using the schema to know which fields are JSON text."""
    props = schemas.schema(schema_name).get("properties", {})
    parsed: dict[str, Any] = {}
    for key, text in record.items():
        prop = props.get(key)
        if prop is not None and _is_string_field(prop):
            parsed[key] = text
            continue
        try:
            parsed[key] = json.loads(text)
        except ValueError:
            raise SchemaError(
                f"{where}: field '{key}' should be JSON text, got {text[:60]!r}"
            ) from None
    return parsed


def scorer_records(metadata: dict[str, dict[str, str]], where: str) -> dict[str, dict[str, Any]]:
    """``label -> scorer record`` of a log's metadata: every ``scorer:<label>`` record, typed
    (``where`` names the log in errors)."""
    return {
        name[len(SCORER_METADATA_PREFIX) :]: decode_record(
            record, "workbench.ScorerMetadata", f"{where}: metadata '{name}'"
        )
        for name, record in metadata.items()
        if name.startswith(SCORER_METADATA_PREFIX)
    }
