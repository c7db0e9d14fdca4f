"""Camera images of a log: the protobuf schema of the image channel, decoded frame batches,
and the cheap checks of image files (format, size, completeness) that ingest makes.

:mod:`workbench.io.log_writer` writes and :mod:`workbench.io.log_reader` reads the channel; this
module knows the message type (foxglove ``CompressedImage``) and turns its JPEG bytes into RGB
arrays.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import LogFormatError, link_loop, no_such


def image_descriptor() -> tuple[type, bytes]:
    """The ``CompressedImage`` message class and its serialized FileDescriptorSet schema."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    # The schema of a protobuf channel is a FileDescriptorSet of the message's file and
    # everything it imports (google/protobuf/timestamp.proto here).
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(file_descriptor: Any) -> None:
        for dep in file_descriptor.dependencies:
            add(dep)
        if file_descriptor.name in seen:
            return
        seen.add(file_descriptor.name)
        file_descriptor.CopyToProto(fds.file.add())

    add(CompressedImage.DESCRIPTOR.file)
    return CompressedImage, fds.SerializeToString()


def _varint(value: int) -> bytes:
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


@functools.cache
def _image_tail(fmt: str, frame_id: str) -> bytes:
    """Fields 3 (format) and 4 (frame_id) of a CompressedImage, the same for every frame."""
    tail = b""
    for tag, text in ((b"\x1a", fmt), (b"\x22", frame_id)):
        if text:
            encoded = text.encode()
            tail += tag + _varint(len(encoded)) + encoded
    return tail


def compressed_image(t_ns: int, data: bytes, fmt: str, frame_id: str) -> bytes:
    """The protobuf encoding of ``foxglove.CompressedImage(timestamp, frame_id, data, format)``.

    Written by hand, byte for byte what ``SerializeToString`` gives (fields in number order:
    1 timestamp, 2 data, 3 format, 4 frame_id; a zero field left out, the timestamp always
    present), at a fraction of the cost of building a message object per frame.
    """
    seconds, nanos = divmod(int(t_ns), 1_000_000_000)
    stamp = (b"\x08" + _varint(seconds) if seconds else b"") + (
        b"\x10" + _varint(nanos) if nanos else b""
    )
    body = b"\x12" + _varint(len(data)) + data if data else b""
    return b"\x0a" + _varint(len(stamp)) + stamp + body + _image_tail(fmt, frame_id)


@dataclass
class CameraBatch:
    """A batch of camera frames in log order: ``frame`` indexes, timestamps and JPEG bytes."""

    frame: np.ndarray  # (B,) int64, index of the frame in the whole log
    t_ns: np.ndarray  # (B,) int64
    jpeg: list[bytes]

    def decode(
        self, where: str = "", like: tuple[int, tuple[int, ...]] | None = None
    ) -> np.ndarray:
        """Decode to ``(B, H, W, 3)`` RGB uint8; a corrupt frame raises naming its index.

        Every frame must have the size of ``like`` (the index and shape of an earlier frame of
        the log; by default the batch's first): a log holds frames of one size, as ingest
        enforces, so a stray frame of another size is named here rather than left to a bare
        ``np.stack`` error that a batch of one would not even raise.
        """
        images = [
            decode_jpeg(data, f"{where} frame {int(i)}")
            for i, data in zip(self.frame, self.jpeg, strict=True)
        ]
        if not images:
            return np.zeros((0, 0, 0, 3), np.uint8)
        first, shape = like if like is not None else (int(self.frame[0]), images[0].shape)
        for i, image in zip(self.frame, images, strict=True):
            if image.shape != shape:
                raise LogFormatError(
                    f"{where} frame {int(i)}: image is {_size(image.shape)} pixels, but frame "
                    f"{first} is {_size(shape)}; every frame of a log must have the same size"
                )
        return np.stack(images)


def _size(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}"  # width x height, as image tools print it


def decode_jpeg(data: bytes, where: str) -> np.ndarray:
    """JPEG (or PNG) bytes -> ``(H, W, 3)`` RGB uint8.

    Raises :class:`LogFormatError` naming ``where`` when the bytes do not decode.
    """
    import cv2

    buffer = np.frombuffer(data, dtype=np.uint8)
    image = cv2.imdecode(buffer, cv2.IMREAD_COLOR) if buffer.size else None
    if image is None:
        raise LogFormatError(
            f"{where}: corrupt or empty image ({len(data)} bytes), expected a JPEG"
        )
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def image_format(data: bytes) -> str:
    """``png`` or ``jpeg`` from the magic bytes (of an image :func:`check_image_bytes` passed)."""
    return "png" if data[:4] == b"\x89PNG" else "jpeg"


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's frame header or a PNG's IHDR, without decoding; None when
    the header cannot be found (the decoder will then say what is wrong)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte before a marker
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
            i += 2
            continue
        # SOF0..SOF15 carry the size; C4 (DHT), C8 (JPG) and CC (DAC) share the range
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height = int.from_bytes(data[i + 5 : i + 7], "big")
            return int.from_bytes(data[i + 7 : i + 9], "big"), height
        i += 2 + int.from_bytes(data[i + 2 : i + 4], "big")
    return None


def check_image_bytes(data: bytes, where: str) -> None:
    """Cheap check that a file is a JPEG or PNG (decoding every frame would halve throughput)."""
    if data[:3] == b"\xff\xd8\xff":
        if b"\xff\xd9" not in data[-64:]:
            raise LogFormatError(f"{where}: truncated JPEG (no end-of-image marker)")
        return
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return
    kind = "empty file" if not data else f"starts with {data[:4]!r}"
    raise LogFormatError(f"{where}: not a JPEG or PNG image ({kind})")


def missing_image(where: str, name: str, folder: Path, *elsewhere: Path) -> str:
    """The error message for an image ``name`` that a recording lists but that is no file in
    ``folder`` (nor at ``elsewhere``): a folder of that name, or a link loop, is named as what
    it is, since "not found" would send the user looking for a file that is there."""
    for path in (folder / name, *elsewhere):
        if path.is_dir():
            return f"{where}: image '{name}': {path} is a folder, expected an image file"
        if link_loop(path) is not None:
            return f"{where}: image '{name}': {no_such(path, 'image file')}"
    return f"{where}: image '{name}' not found in {folder}"
