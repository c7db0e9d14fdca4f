"""Regenerate the documentation frames (docs/images/sim_*.png): one nominal frame and one per
condition, and the tracks (``workbench.sim.gallery``).

Usage: ``.venv/bin/python scripts/sim_gallery.py [OUT_DIR]`` (default ``docs/images``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from workbench.sim.gallery import write_gallery

if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/images")
    for written in write_gallery(out):
        print(written)
