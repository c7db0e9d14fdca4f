"""Write sample_logs/foreign/ros2-bag, the example bag of `workbench ingest ros2`, with rosbags'
own ``Writer`` (MCAP storage, CDR), in the project's environment (rosbags is a dependency):

    .venv/bin/python scripts/make_ros2_sample.py
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.foreign_factories import write_ros2_bag  # noqa: E402

if __name__ == "__main__":
    target = REPO / "sample_logs" / "foreign" / "ros2-bag"
    shutil.rmtree(target, ignore_errors=True)
    write_ros2_bag(target, frames=20, off_track_from=15)
    print(f"wrote {target}", file=sys.stderr)
