"""misbehaviour-workbench: predict safety failures of self-driving systems from the
uncertainty of the driving network (Grewal, Tonella, Stocco, ICST 2024)."""

from __future__ import annotations

__version__ = "0.1.0"
