"""Tables and figures of a report, built from the evaluation's result tables only."""

from __future__ import annotations
