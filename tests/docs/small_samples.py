"""Small copies of the shipped sample logs, for running documented commands in seconds.

Each log is cut to a short stretch of its own recorded messages (bytes unchanged, timestamps
shifted so that the stretch starts at 0): the first failure of an anomalous log with 1.25 s
before it, or the first two seconds of a failure-free log. The cut keeps what the
documented commands need (a nominal log to calibrate on, anomalous logs with a failure whose
1 s detection window holds frames), so ``score``, ``evaluate``, ``report`` and ``view`` run on
them as on the originals, only on fewer frames.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from workbench.contract import onset_frames
from workbench.io import channels
from workbench.io.copy import same_channel
from workbench.io.frame_table import read_frame_table
from workbench.io.log_reader import LogReader
from workbench.io.log_writer import LogWriter
from workbench.resources import sample_logs_dir

FRAMES_BEFORE_ONSET = 25  # 1.25 s at 20 fps: the 1 s detection window holds frames
FRAMES_AFTER_ONSET = 5
FRAMES_WITHOUT_FAILURE = 40  # two one-second windows to calibrate on


def frame_window(path: Path) -> tuple[int, int]:
    """``(first, stop)`` camera frames of the stretch that the small copy keeps."""
    table = read_frame_table(path)
    onsets = onset_frames(table.df[channels.OFF_TRACK_COLUMN].to_numpy())
    if len(onsets) == 0:
        return 0, min(table.n_frames, FRAMES_WITHOUT_FAILURE)
    first = max(0, int(onsets[0]) - FRAMES_BEFORE_ONSET)
    return first, min(table.n_frames, int(onsets[0]) + FRAMES_AFTER_ONSET)


def cut_log(source: Path, out: Path, first: int, stop: int) -> None:
    """Write the messages of camera frames ``first .. stop - 1`` of ``source`` into ``out``,
    timestamps shifted to start at 0, with every metadata record; the condition in force at
    the first kept frame is kept too (it may have been logged once, before the stretch)."""
    with LogReader(source) as reader:
        times = reader.camera_times()
        start = int(times[first])
        end = int(times[stop - 1]) + 1
        condition = None
        for item in reader.iter_raw(topics=[channels.CONDITION], end_ns=start + 1):
            condition = item
        with LogWriter(out, None) as writer:
            for name, record in reader.metadata().items():
                writer.metadata(name, record)
            ids: dict[int, int] = {}
            messages = list(reader.iter_raw(start_ns=start, end_ns=end))
            if condition is not None and int(condition[2].log_time) < start:
                messages.insert(0, condition)
            for schema, channel, message in messages:
                if channel.id not in ids:
                    ids[channel.id] = same_channel(writer, schema, channel)
                t = max(0, int(message.log_time) - start)
                writer.raw(ids[channel.id], t, bytes(message.data), publish_time=t)


def write_small_samples(dest: Path) -> Path:
    """``dest/sample_logs``: the shipped models, the Udacity example and the recordings of other
    tools as they are, each sample log cut short (:func:`frame_window`)."""
    source = sample_logs_dir()
    folder = dest / "sample_logs"
    shutil.copytree(source, folder, ignore=shutil.ignore_patterns("*.mcap", "selforacle.*"))
    for log in sorted(source.glob("*.mcap")):
        cut_log(log, folder / log.name, *frame_window(log))
    for bag in sorted(source.glob("foreign/*/*.mcap")):  # ROS 2 bags, not simulation logs
        shutil.copy2(bag, folder / bag.relative_to(source))
    return folder
