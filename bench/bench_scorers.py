"""RQ4 cost benchmark of the scorers; the same as `workbench bench scorers` (see docs/scoring.md).

.venv/bin/python bench/bench_scorers.py [--quick] [--out bench_out]
"""

from __future__ import annotations

import sys

from workbench.cli._common import run
from workbench.cli.main import app

if __name__ == "__main__":
    sys.exit(run(app, ["bench", "scorers", *sys.argv[1:]]))
