"""The only code that touches MCAP, CSV and Parquet files. It never imports torch."""

from __future__ import annotations

from workbench.io.atomic import atomic_output, atomic_path, sha256_file
from workbench.io.frame_table import FrameTable, read_frame_table, read_frame_table_cached
from workbench.io.images import CameraBatch, decode_jpeg
from workbench.io.log_reader import LogReader
from workbench.io.log_writer import LogWriter
from workbench.io.metadata import SimulationInfo

__all__ = [
    "CameraBatch",
    "FrameTable",
    "LogReader",
    "LogWriter",
    "SimulationInfo",
    "atomic_output",
    "atomic_path",
    "decode_jpeg",
    "read_frame_table",
    "read_frame_table_cached",
    "sha256_file",
]
