"""Tables and figures of a report, built from the evaluation's result tables only."""

from __future__ import annotations

# the pairs a report's comparisons table shows (workbench.report.tables.shown_pairs); here, free
# of imports, so that options can be checked without loading polars
COMPARISONS = ("paper", "all")
