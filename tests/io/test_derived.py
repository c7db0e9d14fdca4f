"""io/derived.py on its own: scorer channels merged into real MCAP logs and read back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.factories import make_simulation, write_log
from tests.scoring.test_scoring_pipeline import messages
from workbench.errors import SchemaError
from workbench.io import LogReader, read_frame_table, sha256_file
from workbench.io import channels as ch
from workbench.io.derived import (
    ScoreChannel,
    encode_attention_map,
    read_scorer_records,
    write_derived_log,
)


def record(label: str, scorer: str = "test") -> dict:
    return {
        "label": label,
        "scorer": scorer,
        "config": {"k": 1},
        "model_sha256": {"m.safetensors": "0" * 64},
        "source_sha256": "1" * 64,
        "workbench_version": "0",
    }


def constant(label: str, t_ns: np.ndarray, value: float, scorer: str = "test") -> ScoreChannel:
    """A channel scoring every frame ``value``."""
    return ScoreChannel(label, t_ns, np.full(len(t_ns), value), record(label, scorer))


@pytest.fixture
def source(tmp_path):
    return write_log(tmp_path / "sim.mcap", make_simulation(n_frames=6, name="sim"))


def camera_times(path):
    with LogReader(path) as log:
        return log.camera_times()


def test_round_trip_scores_statistics_maps_and_records(source, tmp_path):
    t = camera_times(source)
    maps = [encode_attention_map(np.full((4, 8), v, np.float32)) for v in (0.0, 0.5, 1.0)]
    channel = ScoreChannel(
        label="mc",
        t_ns=t,
        score=np.arange(6, dtype=np.float64) / 10,
        record=record("mc"),
        fields={"mean": np.full(6, 0.25), "variance": np.arange(6) / 10.0},
        n_samples=4,
        images=maps,
    )
    plain = constant("te", t, 1.0)
    before = sha256_file(source)
    out = tmp_path / "out" / "sim.mcap"
    write_derived_log(source, out, [channel, plain], source_sha256=before)

    assert sha256_file(source) == before
    assert messages(out, (ch.UNCERTAINTY_PREFIX, ch.ATTENTION_PREFIX)) == messages(source)
    table = read_frame_table(out)
    np.testing.assert_array_equal(table.df["score:mc"], channel.score)
    np.testing.assert_array_equal(table.df["score:mc:variance"], channel.fields["variance"])
    assert (table.df["score:mc:mean"] == 0.25).all() and (table.df["score:mc:n_samples"] == 4).all()
    assert table.df["score:te"].to_list() == [1.0] * 6 and "score:te:mean" not in table.df.columns
    assert table.scorers == {"mc": record("mc"), "te": record("te")}
    with LogReader(out) as log:
        pngs = [b.jpeg for b in log.iter_camera(10, topic=ch.attention_topic("mc"))]
        assert log.metadata()[ch.SOURCE_METADATA] == {"path": str(source), "sha256": before}
    assert [png for batch in pngs for png in batch] == maps
    assert read_scorer_records(out) == table.scorers


def test_scores_only_sidecar_has_no_source_messages(source, tmp_path):
    t = camera_times(source)
    out = tmp_path / "sim.scores.mcap"
    write_derived_log(
        source,
        out,
        [constant("mc", t, 0.0)],
        source_sha256="x",
        scores_only=True,
    )
    with LogReader(out) as log:
        assert set(log.topics()) == {ch.uncertainty_topic("mc")}
        assert set(log.metadata()) == {ch.SIMULATION_METADATA, "scorer:mc", ch.SOURCE_METADATA}


def test_kept_channels_come_from_the_previous_output_and_replaced_ones_do_not(source, tmp_path):
    t = camera_times(source)
    first = tmp_path / "first.mcap"
    write_derived_log(
        source,
        first,
        [
            constant("a", t, 1.0),
            constant("b", t, 2.0),
        ],
        source_sha256="x",
    )
    # the second output replaces b, keeps a, and is written over the first
    write_derived_log(
        first,
        first,
        [constant("b", t, 3.0, scorer="other")],
        source_sha256="y",
        kept=["a"],
        previous=first,
    )
    table = read_frame_table(first)
    assert table.df["score:a"].to_list() == [1.0] * 6 and table.df["score:b"].to_list() == [3.0] * 6
    assert table.scorers["b"]["scorer"] == "other" and table.scorers["a"] == record("a")
    with LogReader(first) as log:
        for label in ("a", "b"):  # each written once
            assert log.topics()[ch.uncertainty_topic(label)].message_count == 6


def test_a_bad_record_is_refused_and_nothing_is_written(source, tmp_path):
    bad = {**record("mc"), "extra": 1}
    out = tmp_path / "o.mcap"
    with pytest.raises(SchemaError, match="metadata scorer:mc"):
        write_derived_log(
            source,
            out,
            [ScoreChannel("mc", camera_times(source), np.zeros(6), bad)],
            source_sha256="x",
        )
    assert not out.exists()


def test_attention_maps_are_colour_pngs_and_unreadable_logs_have_no_records(tmp_path):
    png = encode_attention_map(np.linspace(0, 1, 32, dtype=np.float32).reshape(4, 8))
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (4, 8, 3)
    (tmp_path / "junk.mcap").write_bytes(b"not mcap")
    assert read_scorer_records(tmp_path / "junk.mcap") == {}
