"""The registry of evaluation protocols: the one place that turns a protocol name into the
object that decides what differs between protocols.

A new protocol is one :class:`~workbench.evaluation.protocols.base.Protocol` subclass and one
:func:`register` call (docs/extending.md). Result tables name their protocol; names written by
earlier versions (the aliases) are read as today's.
"""

from __future__ import annotations

import polars as pl

from workbench import defaults
from workbench.errors import ConfigError
from workbench.evaluation.protocols.base import Protocol
from workbench.evaluation.protocols.corrected import CorrectedProtocol
from workbench.evaluation.protocols.icst2024 import Icst2024Protocol

_PROTOCOLS: dict[str, Protocol] = {}
_ALIASES: dict[str, str] = {}

# What `--protocol both` runs: every registered protocol, in registration order.
EVERY_PROTOCOL = "both"


def register(protocol: Protocol) -> Protocol:
    """Add a protocol (and its aliases) to the registry; returns it."""
    for name in (protocol.name, *protocol.aliases):
        if name in _PROTOCOLS or name in _ALIASES or name == EVERY_PROTOCOL:
            raise ConfigError(f"protocol name '{name}' is already taken")
    _PROTOCOLS[protocol.name] = protocol
    _ALIASES.update({alias: protocol.name for alias in protocol.aliases})
    return protocol


# Registration order is the order of `both` and of the tables: the faithful protocol first.
FAITHFUL = register(Icst2024Protocol()).name
CORRECTED = register(CorrectedProtocol()).name
# The default of evaluations, and the protocol whose thresholds the viewer and the online monitor
# take: its one-second window maximum of raw scores is what an online alarm computes (named in
# workbench.defaults; a KeyError at import unless it is registered).
DEFAULT_PROTOCOL = _PROTOCOLS[defaults.DEFAULT_PROTOCOL].name


def protocol_names() -> tuple[str, ...]:
    """The registered protocols, in registration order."""
    return tuple(_PROTOCOLS)


def canonical_name(name: str) -> str:
    """The registered name of ``name`` or of the protocol it is an alias of.

    Raises:
        ConfigError: no such protocol.
    """
    name = _ALIASES.get(name, name)
    if name not in _PROTOCOLS:
        raise ConfigError(f"protocol must be one of {', '.join(_PROTOCOLS)}, got '{name}'")
    return name


def get_protocol(name: str) -> Protocol:
    """The protocol object of a name or alias (see :func:`canonical_name`)."""
    return _PROTOCOLS[canonical_name(name)]


def resolve_protocols(choice: str) -> tuple[str, ...]:
    """A ``--protocol`` choice: one name or alias, or ``both`` for every protocol (faithful
    first).

    Raises:
        ConfigError: neither.
    """
    if choice == EVERY_PROTOCOL:
        return protocol_names()
    return (canonical_name(choice),)


def ordered(names: list[str] | set[str]) -> list[str]:
    """Protocol names in registration order (faithful first), unknown names after, sorted."""
    present = set(names)
    known = [n for n in _PROTOCOLS if n in present]
    return known + sorted(present - set(known))


def by_protocol(*columns: str | pl.Expr) -> list[str | pl.Expr]:
    """Sort keys: the ``protocol`` column in registration order (as ``both`` runs and writes
    them: faithful first; unknown names after, by name), then ``columns``."""
    rank = {name: i for i, name in enumerate(_PROTOCOLS)}
    order = pl.col("protocol").replace_strict(
        rank,
        default=len(rank),
        return_dtype=pl.Int64,  # pragma: no mutate (what Python int ranks give anyway)
    )
    return [order, "protocol", *columns]


def canonical_protocols(table: pl.DataFrame) -> pl.DataFrame:
    """``table`` with the protocol aliases of its ``protocol`` column (tables written before a
    rename) replaced by today's names; unchanged when it has no such column or alias."""
    if "protocol" not in table.columns or table.schema["protocol"] != pl.String:
        return table
    if not table["protocol"].is_in(list(_ALIASES)).any():
        return table
    return table.with_columns(pl.col("protocol").replace(_ALIASES))


__all__ = [
    "CORRECTED",
    "DEFAULT_PROTOCOL",
    "EVERY_PROTOCOL",
    "FAITHFUL",
    "CorrectedProtocol",
    "Icst2024Protocol",
    "Protocol",
    "by_protocol",
    "canonical_name",
    "canonical_protocols",
    "get_protocol",
    "ordered",
    "protocol_names",
    "register",
    "resolve_protocols",
]
