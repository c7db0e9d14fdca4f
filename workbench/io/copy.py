"""Byte-for-byte copies of a log's messages and metadata into a :class:`LogWriter`.

Derived logs (``workbench score``) hold every message of their source exactly as it was
recorded: the same schema bytes, channel metadata, timestamps and payloads, never re-encoded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from workbench.io.log_reader import LogReader
from workbench.io.log_writer import LogWriter


def copy_messages(
    reader: LogReader,
    writer: LogWriter,
    *,
    skip_topic: Callable[[str], bool] | None = None,
    before_message: Callable[[int], None] | None = None,
) -> int:
    """Copy every message of ``reader`` into ``writer`` in log-time order, byte for byte.

    Each source channel is registered again with its schema's name, encoding and exact bytes,
    its message encoding and its channel metadata; payloads, ``log_time`` and ``publish_time``
    are copied unchanged (sequence numbers are renumbered per channel by the writer).

    Args:
        reader: the source log.
        writer: the destination log (its own ``simulation`` record is not written here: pass
            ``simulation=None`` to the writer and copy the source's with :func:`copy_metadata`).
        skip_topic: topics for which this returns True are not copied.
        before_message: called with each message's ``log_time`` before it is written, so that
            the caller can interleave its own messages in time order.

    Returns:
        The number of messages copied.
    """
    ids: dict[int, int] = {}
    copied = 0
    for schema, channel, message in reader.iter_raw():
        if skip_topic is not None and skip_topic(channel.topic):
            continue
        channel_id = ids.get(channel.id)
        if channel_id is None:
            channel_id = ids[channel.id] = same_channel(writer, schema, channel)
        if before_message is not None:
            before_message(int(message.log_time))
        writer.raw(
            channel_id,
            int(message.log_time),
            bytes(message.data),
            publish_time=int(message.publish_time),
        )
        copied += 1
    return copied


def same_channel(writer: LogWriter, schema: Any, channel: Any) -> int:
    """Register ``channel`` of another log (with its ``schema``, None for schemaless) in
    ``writer`` with the same topic, schema bytes, encodings and metadata; its new id."""
    return writer.channel(
        channel.topic,
        schema.name if schema is not None else "",
        schema.encoding if schema is not None else "",
        bytes(schema.data) if schema is not None else b"",
        channel.message_encoding,
        dict(channel.metadata),
    )


def copy_metadata(
    reader: LogReader, writer: LogWriter, *, skip: Callable[[str], bool] | None = None
) -> list[str]:
    """Copy every metadata record of ``reader`` (string values as they are); returns the names."""
    names: list[str] = []
    for name, record in reader.metadata().items():
        if skip is not None and skip(name):
            continue
        writer.metadata(name, record)
        names.append(name)
    return names
