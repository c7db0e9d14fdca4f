"""Names that become topics, columns and file names: one rule, used by every layer."""

from __future__ import annotations

import re

from workbench.errors import ConfigError

NAME_PATTERN = re.compile(r"[A-Za-z0-9_.\-]+")


def validate_name(name: str, what: str = "scorer label") -> str:
    """``name`` if it holds only letters, digits, ``_``, ``.`` and ``-``; else
    :class:`ConfigError`."""
    if not NAME_PATTERN.fullmatch(name):
        raise ConfigError(f"{what} '{name}' may contain only letters, digits, '_', '.' and '-'")
    return name


def to_name(text: str) -> str:
    """Turn any text into a valid name: runs of other characters become ``-``."""
    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", text).strip("-") or "x"
