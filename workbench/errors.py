"""One error hierarchy for the whole workbench.

The library raises these; the CLI prints the message without a traceback unless ``--debug``
and exits with the error's ``exit_code``. The rule: **2** when the request is wrong (an option
or its value, a number out of range, an unknown scorer, a configuration or campaign setting, an
output that cannot be used as given), **1** when the data or the machine is (a log, CSV, image,
model or results folder that is malformed or missing, a folder that cannot be written, a tool
that failed). Messages say what was expected, what was found and where (file, topic, row,
frame).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""

    exit_code = 1


class UsageError(WorkbenchError):
    """The command was called wrongly (missing or contradictory options)."""

    exit_code = 2


class OutputError(WorkbenchError):
    """An output cannot be written (no permission, no space, a path that cannot be created)."""


class ExternalToolError(WorkbenchError):
    """A program the workbench runs (the rerun viewer, a benchmark subprocess) is missing or
    failed."""


class InputError(WorkbenchError):
    """An input is sound but not what the command needs (an anomalous log given to train on
    nominal driving)."""


class LogFormatError(WorkbenchError):
    """A log (MCAP, CSV, image) is malformed, truncated or foreign."""


class MissingChannelError(LogFormatError):
    """A log lacks a topic that the operation needs."""

    def __init__(
        self,
        path: object,
        topic: str,
        available: list[str] | tuple[str, ...] = (),
        why: str = "",
    ):
        listed = ", ".join(sorted(available)) or "none"
        because = f"; {why}" if why else ""
        super().__init__(
            f"{path}: no messages on topic '{topic}' (topics present: {listed}){because}"
        )
        self.path = path
        self.topic = topic


class SchemaError(LogFormatError):
    """A message or metadata record does not validate against its JSON Schema."""


class UnknownScorerError(WorkbenchError):
    """A scorer name that is not in the registry (a usage error: the name was typed)."""

    exit_code = 2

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
    """A configuration value is out of range or inconsistent (a usage error: options, campaign
    files and configuration objects are what the user asked for)."""

    exit_code = 2


class SettingError(ConfigError):
    """A setting of a request (a field of an options object, a parameter of a verb) is out of
    range, missing, or contradicts another one (a usage error).

    The library speaks in settings, the CLI in flags: ``message`` writes each setting it names
    as ``{name}`` (its name in the library, e.g. ``{jobs}``), and ``settings`` lists them, the
    one at fault first. ``str(error)`` says the names (``jobs must be >= 1``); the CLI renders
    them as its flags (``--jobs must be >= 1``) through :meth:`render`.
    """

    def __init__(self, settings: str | tuple[str, ...], message: str):
        self.settings = (settings,) if isinstance(settings, str) else tuple(settings)
        self.template = message
        super().__init__(self.render(str))

    @property
    def setting(self) -> str:
        """The setting at fault."""
        return self.settings[0]

    def render(self, name: Callable[[str], str]) -> str:
        """The message with each setting written as ``name(setting)`` (the CLI: its flag)."""
        text = self.template
        for setting in self.settings:
            text = text.replace("{" + setting + "}", name(setting))
        return text

    def __reduce__(self) -> tuple[Any, ...]:  # rebuilt from a worker process as it was raised
        return (type(self), (self.settings, self.template))


class PackageDataError(WorkbenchError):
    """The data that ships with the tool (schemas, sample logs) is not where it should be."""


def link_loop(path: object) -> str | None:
    """The symbolic link on the way to ``path`` that leads back to itself (directly or through
    other links), or None when there is none; ``Path.exists`` says False for such a path, as
    for a missing one, and ``Path.resolve`` raises a bare ``RuntimeError``."""
    import errno
    import os
    from pathlib import Path

    def loops(candidate: Path) -> bool:
        try:
            os.stat(candidate)
        except OSError as error:
            return error.errno == errno.ELOOP
        except ValueError:  # an embedded NUL byte: not a path at all
            return False
        return False

    target = Path(str(path))
    if not loops(target):
        return None
    return str(next((p for p in [*reversed(target.parents), target] if loops(p)), target))


def no_such(path: object, what: str = "file") -> str:
    """``PATH: no such WHAT`` for an error message, or ``PATH: symbolic link loop ...`` when a
    link on the way to it leads back to itself (that, not a missing file, is what to fix)."""
    loop = link_loop(path)
    if loop is None:
        return f"{path}: no such {what}"
    at = "" if loop == str(path) else f" at {loop}"
    return (
        f"{path}: symbolic link loop{at} (the link leads back to itself; expected a {what}); "
        "fix or remove the link"
    )
