"""Round trips through real MCAP files: every channel of the contract, metadata, bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.factories import make_jpeg, make_simulation, rerun_mcap_check, write_log
from workbench.errors import LogFormatError, MissingChannelError, SchemaError
from workbench.io import LogReader, LogWriter, SimulationInfo, read_frame_table
from workbench.io import channels as ch
from workbench.io.schemas import SCHEMA_DIR, schema_bytes


def _info(**kw):
    return SimulationInfo(
        **{"name": "s", "benchmark": "b", "role": "nominal", "origin": "test", **kw}
    )


def test_every_channel_round_trips(tmp_path):
    path = tmp_path / "log.mcap"
    jpeg = [make_jpeg(i) for i in range(3)]
    with LogWriter(path, _info(track="lake", seed=7, fps=20.0, extra={"k": [1, 2]})) as log:
        for i in range(3):
            t = i * 50_000_000
            log.camera(t, jpeg[i])
            log.scalar(ch.STEERING, t, -0.25 * i)
            log.scalar(ch.THROTTLE, t, 0.5)
            log.scalar(ch.SPEED, t, 9.0 + i)
            log.scalar(ch.BRAKE, t, 0.0)
            log.scalar(ch.CTE, t, 0.1 * i)
            log.flag(ch.OFF_TRACK, t, i == 2)
            log.condition(t, "night+fog", 0.5 * i)
            log.score("de5", t, 0.01 * i, mean=-0.25 * i, variance=0.01 * i, n_samples=5)
    table = read_frame_table(path)
    df = table.df
    assert df["frame"].to_list() == [0, 1, 2]
    assert df["t_ns"].to_list() == [0, 50_000_000, 100_000_000]
    assert df["steering"].to_list() == [0.0, -0.25, -0.5]
    assert df["speed"].to_list() == [9.0, 10.0, 11.0]
    assert df["off_track"].to_list() == [False, False, True]
    assert df["condition"].to_list() == ["night+fog"] * 3
    assert df["condition_intensity"].to_list() == [0.0, 0.5, 1.0]
    assert df["score:de5"].to_list() == pytest.approx([0.0, 0.01, 0.02])
    assert df["score:de5:n_samples"].to_list() == [5, 5, 5]
    assert table.score_labels == ["de5"]
    assert table.simulation.track == "lake" and table.simulation.seed == 7
    assert table.simulation.extra == {"k": [1, 2]}
    with LogReader(path) as reader:
        batches = list(reader.iter_camera(batch_size=2))
        assert [b.frame.tolist() for b in batches] == [[0, 1], [2]]
        assert [j for b in batches for j in b.jpeg] == jpeg  # bytes as written
        assert batches[0].decode().shape == (2, 16, 32, 3)


def test_files_are_indexed_compressed_and_pass_rerun_check(tmp_path):
    path = write_log(
        tmp_path / "log.mcap", make_simulation(n_frames=40, onsets=[25], scores={"x": np.ones(40)})
    )
    with LogReader(path) as reader:
        summary = reader._summary
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        # one topic and a time range without scanning: only messages in range come back
        times = [
            m.log_time
            for _s, _c, m in reader.iter_raw(
                [ch.STEERING], start_ns=500_000_000, end_ns=1_000_000_000
            )
        ]
        assert times == [int(round(i * 1e9 / 20)) for i in range(10, 20)]
    result = rerun_mcap_check(path)
    assert result.returncode == 0, result.stdout + result.stderr


def test_writer_embeds_the_schema_files(tmp_path):
    path = write_log(tmp_path / "log.mcap", make_simulation(n_frames=3))
    with LogReader(path) as reader:
        embedded = {
            s.name: s.data for s in reader._summary.schemas.values() if s.encoding == "jsonschema"
        }
    for name in ("workbench.Scalar", "workbench.Flag", "workbench.Condition"):
        assert embedded[name] == schema_bytes(name) == (SCHEMA_DIR / f"{name}.json").read_bytes()


def test_alignment_rule_latest_frame_at_or_before(tmp_path):
    path = tmp_path / "log.mcap"
    with LogWriter(path, _info()) as log:
        log.scalar(ch.CTE, 5, 99.0)  # before the first frame: belongs to no frame
        for t in (10, 20, 30, 40):
            log.camera(t, make_jpeg(0))
        log.scalar(ch.CTE, 10, 1.0)  # same timestamp as frame 0
        log.scalar(ch.CTE, 25, 2.0)  # between frames 1 and 2 -> frame 1
        log.scalar(ch.CTE, 27, 3.0)  # also frame 1: the last sample wins
        log.scalar(ch.CTE, 45, 4.0)  # after the last frame -> frame 3
    df = read_frame_table(path).df
    assert df["cte"].to_list() == [1.0, 3.0, None, 4.0]
    assert df["steering"].null_count() == 4  # a channel the log lacks is a null column


def test_exception_inside_writer_leaves_no_file(tmp_path):
    path = tmp_path / "log.mcap"
    with pytest.raises(RuntimeError), LogWriter(path, _info()) as log:
        log.camera(0, make_jpeg(0))
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_invalid_payloads_are_refused_on_write(tmp_path):
    with LogWriter(tmp_path / "a.mcap", _info()) as log:
        with pytest.raises(SchemaError, match="not finite"):
            log.scalar(ch.CTE, 0, float("nan"))
        with pytest.raises(SchemaError, match="workbench.Condition"):
            log.condition(0, "fog", 1.5)
        with pytest.raises(SchemaError, match="workbench.Score"):
            log.score("x", 0, -1.0)


def test_truncated_foreign_and_missing_files_are_clear_errors(tmp_path):
    good = write_log(tmp_path / "good.mcap", make_simulation(n_frames=30))
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(LogFormatError, match="cut.mcap: truncated"):
        read_frame_table(truncated)
    foreign = tmp_path / "foreign.mcap"
    foreign.write_text("name,value\n")
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        read_frame_table(foreign)
    with pytest.raises(LogFormatError, match="no such file"):
        read_frame_table(tmp_path / "absent.mcap")


def test_log_without_camera_or_metadata(tmp_path):
    no_camera = tmp_path / "nocam.mcap"
    with LogWriter(no_camera, _info()) as log:
        log.scalar(ch.CTE, 0, 0.0)
    with pytest.raises(
        MissingChannelError, match=r"nocam.mcap: no messages on topic '/camera/front'.*/track/cte"
    ):
        read_frame_table(no_camera)
    no_meta = tmp_path / "nometa.mcap"
    with LogWriter(no_meta, None) as log:
        log.camera(0, make_jpeg(0))
    with pytest.raises(SchemaError, match="no 'simulation' metadata"):
        read_frame_table(no_meta)


def test_metadata_record_is_validated(tmp_path):
    path = tmp_path / "bad_meta.mcap"
    with LogWriter(path, None) as log:
        log.metadata(
            "simulation",
            {
                "name": "s",
                "benchmark": "b",
                "role": "sideways",
                "origin": "x",
                "workbench_version": "0",
            },
        )
        log.camera(0, make_jpeg(0))
    with pytest.raises(SchemaError, match="role"):
        read_frame_table(path)


def test_non_monotonic_camera_timestamps(tmp_path):
    path = tmp_path / "back.mcap"
    with LogWriter(path, _info()) as log:
        for t in (0, 10, 10):
            log.camera(t, make_jpeg(0))
    with pytest.raises(LogFormatError, match="frame 2 at 10 ns follows frame 1 at 10 ns"):
        read_frame_table(path)


def test_corrupt_jpeg_names_the_frame(tmp_path):
    path = tmp_path / "corrupt.mcap"
    with LogWriter(path, _info()) as log:
        log.camera(0, make_jpeg(0))
        log.camera(1, b"\xff\xd8\xff garbage")
    with LogReader(path) as reader, pytest.raises(LogFormatError, match="frame 1: corrupt"):
        next(reader.iter_camera()).decode(str(path))


def test_metadata_values_are_strings_readable_in_foxglove(tmp_path):
    path = write_log(tmp_path / "log.mcap", make_simulation(n_frames=3))
    with LogReader(path) as reader:
        record = reader.metadata()["simulation"]
    assert record["name"] == "sim" and record["role"] == "anomalous"
    assert json.loads(record["fps"]) == 20.0


def test_parquet_cache_of_frame_tables(tmp_path):
    from workbench.io import read_frame_table_cached

    path = write_log(
        tmp_path / "log.mcap",
        make_simulation(n_frames=12, onsets=[6], scores={"x": np.arange(12.0)}),
    )
    first = read_frame_table_cached(path, tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("*.parquet"))) == 1
    again = read_frame_table_cached(path, tmp_path / "cache")  # from the cache
    assert again.df.equals(first.df) and again.simulation == first.simulation
    write_log(path, make_simulation(n_frames=9))  # a changed log gets a new key
    assert read_frame_table_cached(path, tmp_path / "cache").n_frames == 9


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**63 - 1),
    st.binary(max_size=300),
    st.sampled_from(["jpeg", "png", ""]),
    st.sampled_from(["camera_front", "", "cam/é"]),
)
def test_hand_encoded_images_are_what_protobuf_serialises(t_ns, data, fmt, frame_id):
    from workbench.io.images import compressed_image, image_descriptor

    cls, _ = image_descriptor()
    message = cls(data=data, format=fmt, frame_id=frame_id)
    message.timestamp.FromNanoseconds(t_ns)
    assert compressed_image(t_ns, data, fmt, frame_id) == message.SerializeToString()


def test_a_frames_scalars_in_one_call_are_one_message_per_topic(tmp_path):
    path = tmp_path / "log.mcap"
    with LogWriter(path, _info()) as log:
        for i in range(3):
            log.camera(i * 50_000_000, make_jpeg(i))
            log.scalars(i * 50_000_000, {ch.STEERING: 0.1 * i, ch.SPEED: 8 + i})
    df = read_frame_table(path).df
    np.testing.assert_allclose(df["steering"].to_list(), [0.0, 0.1, 0.2])
    np.testing.assert_allclose(df["speed"].to_list(), [8.0, 9.0, 10.0])
    with LogWriter(tmp_path / "bad.mcap", _info()) as log, pytest.raises(SchemaError) as error:
        log.scalars(50_000_000, {ch.STEERING: 0.0, ch.SPEED: float("nan")})
    assert ch.SPEED in str(error.value) and "t=50000000" in str(error.value)


def _log_embedding_condition_schema(path, properties, monkeypatch):
    """A log whose /sim/condition channel embeds a Condition schema with ``properties``."""
    from workbench.io import schemas

    embedded = {**json.loads(schema_bytes("workbench.Condition")), "properties": properties}
    real = schemas.schema_bytes

    def patched(name):
        return json.dumps(embedded).encode() if name == "workbench.Condition" else real(name)

    monkeypatch.setattr(schemas, "schema_bytes", patched)
    with LogWriter(path, _info()) as log:
        log.camera(0, make_jpeg(0))
        log.condition(0, "fog", 0.5)
    monkeypatch.setattr(schemas, "schema_bytes", real)


def test_logs_of_an_earlier_compatible_condition_schema_stay_readable(tmp_path, monkeypatch):
    # logs recorded before the fault names (with underscores) widened the name pattern
    from workbench.io.schemas import EARLIER_PROPERTIES

    path = tmp_path / "old.mcap"
    (earlier,) = EARLIER_PROPERTIES["workbench.Condition"]
    assert earlier["name"]["pattern"] == "^[a-z]+(\\+[a-z]+)*$"
    _log_embedding_condition_schema(path, earlier, monkeypatch)
    assert read_frame_table(path).df["condition"].to_list() == ["fog"]
    other = {**earlier, "name": {"type": "string"}}
    _log_embedding_condition_schema(tmp_path / "other.mcap", other, monkeypatch)
    with pytest.raises(SchemaError, match="differs from schemas/workbench.Condition.json"):
        read_frame_table(tmp_path / "other.mcap")
