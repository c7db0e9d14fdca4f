"""Driving conditions: parsing ``fog:0.4``, ``night+fog:ramp(0,1)`` and their intensity over a run.

Grammar: ``nominal`` or ``term(+term)*`` with ``term = name[:intensity]`` and ``intensity`` a number
in [0, 1] (fixed over the run) or ``ramp(a,b)`` (linear from ``a`` at the start of the run to
``b`` at its end). A term without an intensity has intensity 1. Names: those of the registered
weather effects (:data:`workbench.sim.weather.EFFECTS`: ``fog``, ``rain``, ``snow``, ``night``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from workbench.errors import ConfigError
from workbench.sim.weather import EFFECTS

NOMINAL = "nominal"
_RAMP = re.compile(r"^ramp\(\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)\s*\)$")


@dataclass(frozen=True)
class ConditionTerm:
    """One component of a condition: its name and intensity at the start and end of the run."""

    name: str
    start: float
    end: float

    @property
    def ramped(self) -> bool:
        return self.start != self.end

    def at(self, fraction: float) -> float:
        """Intensity at ``fraction`` in [0, 1] of the run."""
        f = min(1.0, max(0.0, fraction))
        return self.start + (self.end - self.start) * f

    def spec(self) -> str:
        if self.ramped:
            return f"{self.name}:ramp({self.start:g},{self.end:g})"
        return f"{self.name}:{self.start:g}"


@dataclass(frozen=True)
class Condition:
    """A parsed condition: zero terms (nominal) or one per named effect, in the order given."""

    terms: tuple[ConditionTerm, ...] = ()

    @property
    def name(self) -> str:
        """Canonical name logged on ``/sim/condition``: ``nominal``, ``fog``, ``night+fog``."""
        return "+".join(t.name for t in self.terms) or NOMINAL

    @property
    def ramped(self) -> bool:
        return any(t.ramped for t in self.terms)

    def spec(self) -> str:
        """Canonical full text (round-trips through :func:`parse_condition`)."""
        return "+".join(t.spec() for t in self.terms) or NOMINAL

    def intensities(self, fraction: float) -> dict[str, float]:
        """Intensity of each term at ``fraction`` of the run."""
        return {t.name: t.at(fraction) for t in self.terms}

    def intensity(self, fraction: float) -> float:
        """The one intensity logged with the name: the largest of the terms (0 for nominal)."""
        return max((t.at(fraction) for t in self.terms), default=0.0)


def _parse_number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"condition '{where}': intensity '{text}' is not a number") from None
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"condition '{where}': intensity must be in [0, 1], got {value:g}")
    return value


def parse_condition(text: str) -> Condition:
    """Parse a condition string (see the module docstring).

    Raises:
        ConfigError: unknown name, repeated name, or intensity outside [0, 1].
    """
    source = text.strip()
    if source.lower() in ("", NOMINAL):
        return Condition()
    terms: list[ConditionTerm] = []
    for raw in source.split("+"):
        part = raw.strip()
        name, _, intensity = part.partition(":")
        name = name.strip().lower()
        if name not in EFFECTS:
            raise ConfigError(
                f"condition '{text}': unknown effect '{name}'. Available: {', '.join(EFFECTS)} "
                f"(combine with '+', e.g. night+fog:0.5), or {NOMINAL}"
            )
        if any(t.name == name for t in terms):
            raise ConfigError(f"condition '{text}': '{name}' appears twice")
        intensity = intensity.strip()
        if not intensity:
            start = end = 1.0
        elif match := _RAMP.match(intensity):
            start, end = _parse_number(match.group(1), text), _parse_number(match.group(2), text)
        else:
            start = end = _parse_number(intensity, text)
        terms.append(ConditionTerm(name, start, end))
    return Condition(tuple(terms))
