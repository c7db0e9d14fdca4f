"""Derived logs: a simulation log with scorer channels merged in, and attention-map images.

A derived log holds every message of its source copied byte for byte (:mod:`workbench.io.copy`),
one ``/uncertainty/<label>`` channel per scorer output (ThirdEye optionally also
``/attention/<label>`` PNG images), a ``scorer:<label>`` metadata record per channel and a
``source`` record. A scores-only sidecar holds the source's ``simulation`` record, the scorer
channels and their records, no camera. Channels of an earlier output of the same source can be
carried over unchanged, so that a resumed run only adds what is new.

Everything here takes plain arrays and records (never a scorer), so that ``io`` stays free of
torch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import LogFormatError, WorkbenchError
from workbench.io import channels

SCORER_RECORD_SCHEMA = "workbench.ScorerMetadata"
_SCORER_TOPIC_PREFIXES = (channels.UNCERTAINTY_PREFIX, channels.ATTENTION_PREFIX)


@dataclass(frozen=True)
class ScoreChannel:
    """One ``/uncertainty/<label>`` channel to write into a derived log.

    Attributes:
        label: the channel label (``/uncertainty/<label>``, ``scorer:<label>``).
        t_ns: ``(n,)`` camera timestamps of the scored frames.
        score: ``(n,)`` scores, higher = more likely to misbehave.
        fields: per-frame statistics written beside the score (``mean``, ``variance``, ``std``),
            each ``(n,)``, in the order they are written.
        n_samples: samples or members behind the statistics (written with every score), or None.
        images: PNG attention maps of the first ``len(images)`` frames (``/attention/<label>``).
        record: the ``scorer:<label>`` metadata record (schema ``workbench.ScorerMetadata``).
    """

    label: str
    t_ns: np.ndarray
    score: np.ndarray
    record: dict[str, Any]
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    n_samples: int | None = None
    images: list[bytes] = field(default_factory=list)


def encode_attention_map(attention: np.ndarray) -> bytes:
    """An ``(h, w)`` map in [0, 1] -> PNG bytes (a colour map, so that it can be looked at)."""
    import cv2

    grey = np.clip(attention * 255.0 + 0.5, 0, 255).astype(np.uint8)
    ok, png = cv2.imencode(".png", cv2.applyColorMap(grey, cv2.COLORMAP_JET))
    if not ok:
        raise LogFormatError("could not encode an attention map as PNG")
    return png.tobytes()


def read_scorer_records(path: str | Path) -> dict[str, dict[str, Any]]:
    """``label -> scorer record`` of an existing derived log (empty if it is unreadable)."""
    from workbench.io.mcap_log import LogReader
    from workbench.io.metadata import decode_record

    prefix = channels.SCORER_METADATA_PREFIX
    try:
        with LogReader(path) as log:
            return {
                name[len(prefix) :]: decode_record(record, SCORER_RECORD_SCHEMA)
                for name, record in log.metadata().items()
                if name.startswith(prefix)
            }
    except WorkbenchError:
        return {}


def write_derived_log(
    source: Path,
    output: Path,
    new: Sequence[ScoreChannel],
    *,
    source_sha256: str,
    scores_only: bool = False,
    kept: Sequence[str] = (),
    previous: Path | None = None,
) -> None:
    """Write the derived log (or scores-only sidecar) of ``source`` to ``output`` atomically.

    Args:
        source: the simulation log (never modified).
        output: the derived log to write (``previous`` may be the same file).
        new: the channels computed now, in the order their records are written.
        source_sha256: sha256 of ``source`` (the ``source`` record).
        scores_only: write the sidecar (no source messages) instead of a full derived log.
        kept: labels whose channels and records are copied from ``previous`` unchanged.
        previous: an earlier output of the same source holding the ``kept`` channels.
    """
    from workbench.io import schemas
    from workbench.io.copy import copy_messages, copy_metadata
    from workbench.io.mcap_log import LogReader, LogWriter

    replaced = {c.label for c in new} | set(kept)
    pending = _pending_messages(new)
    cursor = 0

    with LogReader(source) as reader, LogWriter(output, None) as writer:

        def flush(before: int | None) -> None:
            nonlocal cursor
            while cursor < len(pending) and (before is None or pending[cursor][0] < before):
                pending[cursor][2](writer)
                cursor += 1

        if scores_only:
            simulation = reader.metadata()[channels.SIMULATION_METADATA]
            writer.metadata(channels.SIMULATION_METADATA, simulation)
            flush(None)
        else:
            copy_metadata(reader, writer, skip=lambda name: _owned_record(name, replaced))
            copy_messages(
                reader, writer, skip_topic=lambda t: _owned_topic(t, replaced), before_message=flush
            )
            flush(None)
        if kept and previous is not None:
            kept_topics = {p + label for label in kept for p in _SCORER_TOPIC_PREFIXES}
            kept_records = {channels.SCORER_METADATA_PREFIX + label for label in kept}
            with LogReader(previous) as old:
                copy_messages(old, writer, skip_topic=lambda topic: topic not in kept_topics)
                copy_metadata(old, writer, skip=lambda name: name not in kept_records)
        for channel in new:
            label = channel.record["label"]
            schemas.validate(
                SCORER_RECORD_SCHEMA, channel.record, f"{output}: metadata scorer:{label}"
            )
            writer.metadata(channels.SCORER_METADATA_PREFIX + label, channel.record)
        writer.metadata(channels.SOURCE_METADATA, {"path": str(source), "sha256": source_sha256})


def _owned_topic(topic: str, labels: set[str]) -> bool:
    """A scorer channel of one of ``labels`` (replaced, so not copied from the source)."""
    return any(topic.startswith(p) and topic[len(p) :] in labels for p in _SCORER_TOPIC_PREFIXES)


def _owned_record(name: str, labels: set[str]) -> bool:
    if name == channels.SOURCE_METADATA:
        return True
    prefix = channels.SCORER_METADATA_PREFIX
    return name.startswith(prefix) and name[len(prefix) :] in labels


_WriteMessage = Callable[[Any], None]


def _pending_messages(new: Sequence[ScoreChannel]) -> list[tuple[int, int, _WriteMessage]]:
    """Every new message, in time order (ties: the order computed), as ``(t, index, write)``;
    each is written just before the first source message after it."""
    pending: list[tuple[int, int, _WriteMessage]] = []
    for channel in new:
        for i, t in enumerate(channel.t_ns):
            fields: dict[str, Any] = {k: float(v[i]) for k, v in channel.fields.items()}
            if channel.n_samples is not None:
                fields["n_samples"] = int(channel.n_samples)
            write = _score_writer(channel.label, int(t), float(channel.score[i]), fields)
            pending.append((int(t), len(pending), write))
        for i, png in enumerate(channel.images):
            t = int(channel.t_ns[i])
            pending.append((t, len(pending), _image_writer(channel.label, t, png)))
    pending.sort(key=lambda item: (item[0], item[1]))
    return pending


def _score_writer(label: str, t: int, value: float, fields: dict[str, Any]) -> _WriteMessage:
    return lambda writer: writer.score(label, t, value, **fields)


def _image_writer(label: str, t: int, png: bytes) -> _WriteMessage:
    return lambda writer: writer.image(channels.attention_topic(label), t, png, fmt="png")


def sidecar_source(path: str | Path, *, log: Any = None) -> str | None:
    """The source log that ``path`` is a scores-only sidecar of (its ``source`` record), or
    None when ``path`` has camera frames (a simulation or derived log); ``log``: an open
    :class:`~workbench.io.mcap_log.LogReader` of ``path`` to read instead (it stays open).

    Raises:
        LogFormatError: ``path`` is not a readable log.
    """
    from contextlib import nullcontext

    from workbench.io.mcap_log import LogReader

    with LogReader(path) if log is None else nullcontext(log) as log:
        if channels.CAMERA in log.topics():
            return None
        return log.metadata().get(channels.SOURCE_METADATA, {}).get("path")
