"""The verbs of the workbench as library functions (one module per verb).

The CLI calls these; so can notebooks and scripts. Each takes a frozen config and paths,
does the work through the lower layers, and returns a small result object.
"""

from __future__ import annotations
