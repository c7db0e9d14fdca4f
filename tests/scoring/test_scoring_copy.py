"""workbench.io.copy: messages and metadata copied byte for byte (what derived logs rely on)."""

from __future__ import annotations

from tests.factories import make_simulation, rerun_mcap_check, write_log
from workbench.io import LogReader, LogWriter
from workbench.io.copy import copy_messages, copy_metadata


def everything(path):
    with LogReader(path) as log:
        rows = [
            (
                c.topic,
                c.message_encoding,
                dict(c.metadata),
                s.name if s else None,
                s.encoding if s else None,
                bytes(s.data) if s else None,
                m.log_time,
                m.publish_time,
                bytes(m.data),
            )
            for s, c, m in log.iter_raw()
        ]
        return rows, log.metadata()


def test_copy_keeps_schemas_channel_metadata_times_and_payloads(tmp_path):
    source = tmp_path / "src.mcap"
    write_log(source, make_simulation(n_frames=5, image_shape=(16, 32)))
    # a foreign channel with its own metadata, a schema-less channel, publish time != log time
    extra = tmp_path / "extra.mcap"
    with LogReader(source) as reader, LogWriter(extra, None) as writer:
        copy_metadata(reader, writer)
        copy_messages(reader, writer)
        foreign = writer.channel(
            "/foreign",
            "my.Thing",
            "jsonschema",
            b'{"type": "object"}',
            "json",
            {"owner": "someone"},
        )
        writer.raw(foreign, 10, b'{"a": 1}', publish_time=7)
        bare = writer.channel("/bare", "", "", b"", "application/octet-stream")
        writer.raw(bare, 20, b"\x00\x01\x02")
    copy = tmp_path / "copy.mcap"
    calls = []
    with LogReader(extra) as reader, LogWriter(copy, None) as writer:
        names = copy_metadata(reader, writer)
        count = copy_messages(reader, writer, before_message=calls.append)
    assert names == ["simulation"]
    assert count == len(calls) and calls == sorted(calls)
    assert everything(copy) == everything(extra)
    assert rerun_mcap_check(copy).returncode == 0


def test_copy_can_leave_topics_and_records_out(tmp_path):
    source = write_log(
        tmp_path / "src.mcap",
        make_simulation(n_frames=3, image_shape=(16, 32), scores={"old": [0.1, 0.2, 0.3]}),
    )
    out = tmp_path / "out.mcap"
    with LogReader(source) as reader, LogWriter(out, None) as writer:
        copy_metadata(reader, writer, skip=lambda name: name == "simulation")
        copy_messages(reader, writer, skip_topic=lambda topic: topic.startswith("/uncertainty/"))
    with LogReader(out) as log:
        assert "/uncertainty/old" not in log.topics() and "/camera/front" in log.topics()
        assert "simulation" not in log.metadata()
