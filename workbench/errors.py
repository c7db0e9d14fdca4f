"""One error hierarchy for the whole workbench.

The library raises these; the CLI prints the message and exits 1 (2 for usage errors)
without a traceback unless ``--debug``. Messages say what was expected, what was found
and where (file, topic, row, frame).
"""

from __future__ import annotations


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""

    exit_code = 1


class UsageError(WorkbenchError):
    """The command was called wrongly (missing or contradictory options)."""

    exit_code = 2


class LogFormatError(WorkbenchError):
    """A log (MCAP, CSV, image) is malformed, truncated or foreign."""


class MissingChannelError(LogFormatError):
    """A log lacks a topic that the operation needs."""

    def __init__(self, path: object, topic: str, available: list[str] | tuple[str, ...] = ()):
        listed = ", ".join(sorted(available)) or "none"
        super().__init__(f"{path}: no messages on topic '{topic}' (topics present: {listed})")
        self.path = path
        self.topic = topic


class SchemaError(LogFormatError):
    """A message or metadata record does not validate against its JSON Schema."""


class UnknownScorerError(WorkbenchError):
    """A scorer name that is not in the registry."""

    def __init__(self, name: str, available: list[str] | tuple[str, ...]):
        super().__init__(
            f"unknown scorer '{name}'. Available scorers: {', '.join(sorted(available))}"
        )
        self.name = name


class CalibrationError(WorkbenchError):
    """A threshold cannot be fitted (no nominal data, degenerate scores, failed fit)."""


class ModelError(WorkbenchError):
    """A checkpoint is missing, unreadable or of the wrong architecture."""


class ConfigError(WorkbenchError):
    """A configuration value is out of range or inconsistent."""


class PackageDataError(WorkbenchError):
    """The data that ships with the tool (schemas, sample logs) is not where it should be."""
