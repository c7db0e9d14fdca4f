"""Reading ROS 2 bags (rosbag2 folders with MCAP or SQLite storage, CDR messages) with rosbags.

A topic map names which topics become which channels: ``camera`` (``sensor_msgs/msg/
CompressedImage``; its ``format`` may read ``jpeg``, ``png`` or cv_bridge's ``"bgr8; jpeg
compressed bgr8"``: the JPEG or PNG bytes are kept as they are), ``steering`` and optionally
``speed``, ``cte`` (numbers) and ``off_track`` (a boolean). A numeric topic is ``TOPIC`` (the
message's ``data`` field, as ``std_msgs/msg/Float32``) or ``TOPIC:FIELD.PATH`` (e.g.
``/drive:drive.steering_angle`` of an ``ackermann_msgs/msg/AckermannDriveStamped``).

Times are the bag's receive times (scalar messages such as ``std_msgs/msg/Float32`` have no
header, and a header's stamp may be on another clock). Each camera frame takes the latest value
of every other topic received at or before it (zero-order hold); frames before every mapped topic
has spoken are skipped and counted, and a value older than ``max_hold_s`` is an error naming
the topic and the frame.

Units, REP 103: steering is the front-wheel angle in radians, + = left; the contract's steering
is + = right in [-1, 1], so ``steering = -angle / max_steering_angle`` (25 degrees by default,
the full lock of the Udacity and built-in simulators), or ``-value`` for a topic already
normalised to [-1, 1]. Speed is m/s and recorded in m/s. A ``cte`` topic is a lateral offset on
REP 103's y axis (+ = left of the centre line) and is negated (contract: + = right).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, LogFormatError
from workbench.io.recording import RecordedFrame, Recording, finite

IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
STEERING_UNITS = ("rad", "normalised")
DEFAULT_MAX_STEERING_DEG = 25.0
DEFAULT_MAX_HOLD_S = 1.0
_NUMERIC = ("steering", "speed", "cte")


@dataclass(frozen=True)
class TopicMap:
    """Which bag topics become which channels, and how steering converts.

    Attributes:
        camera: a ``sensor_msgs/msg/CompressedImage`` topic.
        steering: ``TOPIC`` or ``TOPIC:FIELD.PATH`` (default field ``data``).
        speed, cte, off_track: optional, the same form.
        steering_unit: ``rad`` (REP 103 wheel angle) or ``normalised`` ([-1, 1], + = left).
        max_steering_angle_deg: the wheel angle of full lock (steering +-1), degrees.
        max_hold_s: how old the value held for a frame may be, seconds.
    """

    camera: str
    steering: str
    speed: str | None = None
    cte: str | None = None
    off_track: str | None = None
    steering_unit: str = "rad"
    max_steering_angle_deg: float = DEFAULT_MAX_STEERING_DEG
    max_hold_s: float = DEFAULT_MAX_HOLD_S

    def __post_init__(self) -> None:
        if self.steering_unit not in STEERING_UNITS:
            raise ConfigError(
                f"steering_unit must be one of {', '.join(STEERING_UNITS)}, "
                f"got '{self.steering_unit}'"
            )
        angle = self.max_steering_angle_deg
        if not (math.isfinite(angle) and 0 < angle < 90):
            raise ConfigError(f"max_steering_angle_deg must be in (0, 90), got {angle}")
        if not (math.isfinite(self.max_hold_s) and self.max_hold_s > 0):
            raise ConfigError(f"max_hold_s must be a positive number, got {self.max_hold_s}")
        for key in ("camera", "steering"):
            if not getattr(self, key):
                raise ConfigError(f"the topic map needs a {key} topic")

    def scalars(self) -> dict[str, str]:
        """Channel key -> topic spec of the mapped topics other than the camera."""
        named = {k: getattr(self, k) for k in (*_NUMERIC, "off_track")}
        return {key: spec for key, spec in named.items() if spec}


def split_spec(spec: str) -> tuple[str, str]:
    """``/drive:drive.steering_angle`` -> (``/drive``, ``drive.steering_angle``); a bare
    topic reads ``data``."""
    topic, _, field = spec.partition(":")
    return topic, field or "data"


def _field(message: Any, path: str, where: str) -> Any:
    value = message
    for part in path.split("."):
        if not hasattr(value, part):
            known = [k for k in getattr(value, "__dataclass_fields__", {}) if k != "__msgtype__"]
            raise LogFormatError(
                f"{where}: message has no field '{part}' (of '{path}'); its fields: "
                f"{', '.join(known) or 'none'}"
            )
        value = getattr(value, part)
    return value


def find_bag(source: str | Path) -> Path:
    """A rosbag2 folder (``metadata.yaml`` beside the storage files), or one of its files."""
    path = Path(source)
    if path.is_file():
        path = path.parent
    if not (path / "metadata.yaml").is_file():
        raise LogFormatError(
            f"{path}: not a ROS 2 bag folder (no metadata.yaml; `ros2 bag record` writes one "
            "beside the .mcap)"
        )
    return path


class _Series:
    """The received (time, value) pairs of one mapped topic, for zero-order hold."""

    def __init__(self, key: str, spec: str) -> None:
        self.key, self.spec = key, spec
        self.times: list[int] = []
        self.values: list[Any] = []

    def at(self, t_ns: int, max_hold_s: float, where: str) -> Any | None:
        i = bisect_right(self.times, t_ns)
        if i == 0:
            return None
        age = (t_ns - self.times[i - 1]) / 1e9
        if age > max_hold_s:
            raise LogFormatError(
                f"{where}: the latest {self.spec} message is {age:.3f} s old, more than "
                f"--max-hold {max_hold_s:g} s (the topic stopped publishing?)"
            )
        return self.values[i - 1]


def _convert(key: str, value: Any, topics: TopicMap, where: str) -> float | bool:
    if key == "off_track":
        return bool(value)
    number = finite(value, where, key)
    if key == "cte":
        return -number
    if key != "steering":
        return number
    full_lock = math.radians(topics.max_steering_angle_deg)
    steering = -number / full_lock if topics.steering_unit == "rad" else -number
    if abs(steering) > 1.0 + 1e-9:
        raise LogFormatError(
            f"{where}: steering {number:g} ({topics.steering_unit}) is beyond full lock "
            f"({topics.max_steering_angle_deg:g} degrees); give the vehicle's with "
            "--max-steering-angle"
        )
    return steering


def _read_topics(bag: Path, topics: TopicMap) -> tuple[list[tuple[int, Any]], list[_Series], str]:
    """Camera messages, the scalar series, and the storage the bag uses."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    series = [_Series(key, spec) for key, spec in topics.scalars().items()]
    wanted = {topics.camera: None, **{split_spec(s.spec)[0]: s for s in series}}
    images: list[tuple[int, Any]] = []
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            found = {c.topic: c for c in reader.connections}
            for topic in wanted:
                if topic not in found:
                    raise LogFormatError(
                        f"{bag}: no topic {topic} in the bag; its topics: "
                        f"{', '.join(sorted(found)) or 'none'}"
                    )
            if found[topics.camera].msgtype != IMAGE_TYPE:
                raise LogFormatError(
                    f"{bag}: topic {topics.camera} is {found[topics.camera].msgtype}, expected "
                    f"{IMAGE_TYPE} (the log keeps the recorded JPEG or PNG bytes)"
                )
            connections = [found[t] for t in wanted]
            for conn, t_ns, raw in reader.messages(connections=connections):
                message = reader.deserialize(raw, conn.msgtype)
                target = wanted[conn.topic]
                if target is None:
                    images.append((t_ns, message))
                    continue
                where = f"{bag}: topic {conn.topic} at t={t_ns} ns"
                target.times.append(t_ns)
                target.values.append(_field(message, split_spec(target.spec)[1], where))
    except LogFormatError:
        raise
    except Exception as error:  # noqa: BLE001 - rosbags raises a family of its own errors
        raise LogFormatError(
            f"{bag}: cannot read the bag ({type(error).__name__}: {error})"
        ) from None
    storages = {".mcap": "MCAP", ".db3": "SQLite"}
    found_storage = sorted({storages[p.suffix] for p in bag.iterdir() if p.suffix in storages})
    return images, series, " + ".join(found_storage) or "unknown storage"


def read_bag(source: str | Path, topics: TopicMap) -> Recording:
    """Read a ROS 2 bag through ``topics`` (see the module docstring).

    Raises:
        LogFormatError: not a bag, a mapped topic missing or of the wrong type, a field
            missing, a value held too long or beyond full lock (names topic and time).
    """
    bag = find_bag(source)
    images, series, storage = _read_topics(bag, topics)
    frames: list[RecordedFrame] = []
    early = 0
    formats: set[str] = set()
    for t_ns, message in images:
        where = f"{bag}: topic {topics.camera} at t={t_ns} ns"
        held = {s.key: s.at(t_ns, topics.max_hold_s, where) for s in series}
        if any(value is None for value in held.values()):
            early += 1
            continue
        formats.add(str(message.format))
        converted = {k: _convert(k, v, topics, where) for k, v in held.items()}
        off_track = converted.pop("off_track", None)
        frames.append(
            RecordedFrame(
                where=where,
                t_ns=int(t_ns),
                image=bytes(message.data),
                image_name=f"{topics.camera}@{t_ns}",
                values=converted,  # type: ignore[arg-type]
                off_track=None if off_track is None else bool(off_track),
            )
        )
    if not frames:
        raise LogFormatError(
            f"{bag}: none of the {len(images)} {topics.camera} frames has a value of every "
            f"mapped topic ({', '.join(s.spec for s in series)}) at or before it"
        )
    extra = {
        "format": f"rosbag2 ({storage} storage, CDR), read with rosbags",
        "topic_map": {k: v for k, v in vars(topics).items() if v is not None},
        "image_formats": sorted(formats),
        "frames_before_every_topic": early,
        "steering_convention": f"REP 103 ({topics.steering_unit}, + = left), converted to "
        f"[-1, 1] + = right with full lock {topics.max_steering_angle_deg:g} degrees",
        "speed_unit": "m/s (REP 103)",
        "cte_convention": "REP 103 y offset (+ = left), negated to + = right",
    }
    return Recording(
        source=bag,
        origin="ros2-bag",
        simulator="ros2",
        name=bag.resolve().name,
        frames=frames,
        inputs=sorted(p for p in bag.iterdir() if p.is_file()),
        timestamp_source="bag receive time",
        extra=extra,
    )


def read_topic_map(path: str | Path | None, **given: Any) -> TopicMap:
    """A :class:`TopicMap` from a TOML file (``camera = "/cam/compressed"``, ``steering = ...``,
    the field names of :class:`TopicMap`) with the options ``given`` (not None) on top."""
    import tomllib

    table: dict[str, Any] = {}
    if path is not None:
        try:
            table = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as error:
            raise ConfigError(f"{path}: cannot read the topic map ({error.strerror})") from None
        except tomllib.TOMLDecodeError as error:
            raise ConfigError(f"{path}: not a TOML file ({error})") from None
        unknown = sorted(set(table) - set(TopicMap.__dataclass_fields__))
        if unknown:
            raise ConfigError(
                f"{path}: unknown key(s) {', '.join(unknown)}; a topic map has "
                f"{', '.join(TopicMap.__dataclass_fields__)}"
            )
    table.update({key: value for key, value in given.items() if value is not None})
    for key in ("camera", "steering"):
        if not table.get(key):
            raise ConfigError(f"the topic map needs a {key} topic (--{key} or {key} = in --map)")
    try:
        return TopicMap(**table)
    except TypeError as error:
        raise ConfigError(f"{path or 'topic map'}: {error}") from None
