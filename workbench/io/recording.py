"""What the readers of foreign recordings (udacity-gym, Donkey Car tubs, ROS 2 bags) hand to
``ingest``: frames in the contract's units, with where each came from for error messages.

Each reader converts its source's units and sign conventions into the simulation-log contract
(steering in [-1, 1], + = right; speed as recorded, its unit named in :attr:`Recording.extra`;
CTE in metres, + = right of centre) and says which convention it converted from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import LogFormatError
from workbench.io import channels
from workbench.io.images import check_image_bytes, image_size

SCALAR_TOPICS = {
    "steering": channels.STEERING,
    "throttle": channels.THROTTLE,
    "speed": channels.SPEED,
    "cte": channels.CTE,
}
"""The scalar values a reader may fill and the channel each becomes."""


@dataclass(frozen=True)
class RecordedFrame:
    """One camera frame and the values that hold at its time.

    Attributes:
        where: where the frame is in the source (``log.csv: line 5``), for error messages.
        t_ns: timestamp on the source's clock, nanoseconds.
        image: the image file, or its bytes (a bag message).
        image_name: the file name or ``topic@t``, for error messages.
        values: contract keys of :data:`SCALAR_TOPICS`, already converted.
        off_track: the off-track flag, when the source has one.
        session: the recording session the source says the frame belongs to (Donkey).
        line: the CSV line (sources written as CSV), 0 otherwise.
    """

    where: str
    t_ns: int
    image: Path | bytes
    image_name: str
    values: dict[str, float]
    off_track: bool | None = None
    session: str | None = None
    line: int = 0

    def image_bytes(self) -> bytes:
        """The image as recorded, after a cheap check that it is a JPEG or PNG."""
        if isinstance(self.image, bytes):
            data = self.image
        else:
            try:
                data = self.image.read_bytes()
            except OSError as error:
                raise LogFormatError(
                    f"{self.where}: cannot read image {self.image} ({error.strerror})"
                ) from None
        check_image_bytes(data, f"{self.where}: image {self.image_name}")
        return data


@dataclass
class Recording:
    """A foreign recording read and converted, not yet written.

    Attributes:
        source: the folder or bag the user named.
        origin: ``udacity-gym``, ``donkey-tub`` or ``ros2-bag`` (the log's ``origin``).
        simulator: what recorded it.
        name: the default simulation name (the source folder's name).
        frames: in recording order.
        inputs: every file read (an output must never replace one).
        timestamp_source: where the timestamps come from, in words.
        extra: metadata beside the simulation record: units and conventions converted from,
            format version, what was skipped.
        track: the track or map, when the source says.
    """

    source: Path
    origin: str
    simulator: str
    name: str
    frames: list[RecordedFrame]
    inputs: list[Path]
    timestamp_source: str
    extra: dict[str, Any] = field(default_factory=dict)
    track: str = ""


class FrameSizes:
    """Every frame of a log must have the size of the first (a stray thumbnail would fail much
    later, in ``score``, naming no frame)."""

    def __init__(self) -> None:
        self.size: tuple[int, int] | None = None
        self.first: RecordedFrame | None = None

    def __call__(self, frame: RecordedFrame, data: bytes) -> None:
        size = image_size(data)
        if size is None:
            return
        if self.first is None or self.size is None:
            self.size, self.first = size, frame
            return
        if size != self.size:
            raise LogFormatError(
                f"{frame.where}: image {frame.image_name} is {size[0]}x{size[1]} pixels, but the "
                f"recording's frames are {self.size[0]}x{self.size[1]} ({self.first.where}); "
                "every frame of a log must have the same size"
            )


def check_increasing(frames: list[RecordedFrame], what: str) -> None:
    """Timestamps of one session must strictly increase (names both frames otherwise)."""
    for previous, frame in zip(frames, frames[1:], strict=False):
        if frame.t_ns <= previous.t_ns:
            step = (frame.t_ns - previous.t_ns) / 1e9
            raise LogFormatError(
                f"{frame.where}: timestamp ({what}) does not increase after {previous.where} "
                f"({step:+.3f} s); expected frames in time order"
            )


def finite(value: Any, where: str, name: str) -> float:
    """``value`` as a finite float, or a :class:`LogFormatError` naming ``where`` and ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise LogFormatError(f"{where}: '{name}': expected a number, got {value!r}") from None
    if number != number or abs(number) == float("inf"):
        raise LogFormatError(f"{where}: '{name}': value {value!r} is not finite")
    return number
