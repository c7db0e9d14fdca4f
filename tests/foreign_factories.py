"""ROS 2 bags written with rosbags' own ``Writer`` (MCAP storage, CDR), for the ingest tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tests.factories import make_jpeg

CAMERA, STEERING, SPEED, OFF_TRACK = "/camera/compressed", "/steering", "/speed", "/off_track"


def steering_rad(t_s: float) -> float:
    """The steering topic's wheel angle at ``t_s`` (REP 103: + = left), within 25 degrees."""
    return 0.2 * math.sin(t_s)


def write_ros2_bag(
    path: Path,
    *,
    frames: int = 6,
    camera_hz: float = 20.0,
    steering_hz: float = 50.0,
    steering_delay_s: float = 0.0,
    off_track_from: int | None = None,
    image_format: str = "bgr8; jpeg compressed bgr8",
    storage: str = "mcap",
) -> Path:
    """A bag with a CompressedImage camera, Float32 steering (rad) and speed (m/s) at their
    own rates, and optionally a Bool off-track topic that turns true at frame ``off_track_from``.
    The first steering message comes ``steering_delay_s`` after the first frame."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    Image = store.types["sensor_msgs/msg/CompressedImage"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Float32 = store.types["std_msgs/msg/Float32"]
    Bool = store.types["std_msgs/msg/Bool"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    start = 1_700_000_000_000_000_000
    period = 1e9 / camera_hz
    end = start + int(frames * period)
    messages = []  # (t_ns, topic, message, type)
    for i in range(frames):
        t = start + int(i * period)
        header = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="camera")
        data = np.frombuffer(make_jpeg(seed=i, height=16, width=32), dtype=np.uint8)
        messages.append((t, CAMERA, Image(header=header, format=image_format, data=data), Image))
        if off_track_from is not None:
            messages.append((t - 1000, OFF_TRACK, Bool(data=i >= off_track_from), Bool))
    t = start + int(steering_delay_s * 1e9) - int(1e9 / steering_hz) // 2
    while t < end:
        value = steering_rad((t - start) / 1e9)
        messages.append((t, STEERING, Float32(data=value), Float32))
        t += int(1e9 / steering_hz)
    for k in range(int(frames * 10 / camera_hz) + 1):
        messages.append((start + k * 100_000_000 - 1, SPEED, Float32(data=5.0 + k), Float32))
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for t, topic, message, kind in sorted(messages, key=lambda m: m[0]):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, kind.__msgtype__, typestore=store)
            writer.write(connections[topic], t, store.serialize_cdr(message, kind.__msgtype__))
    return path
