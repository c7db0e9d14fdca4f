"""`ingest udacity-gym`, `ingest donkey`, `ingest ros2`: the example recordings of each format
(written by the ecosystems' own code, sample_logs/foreign/README.md) become simulation logs
with the right frames, timestamps, units and sessions, through the CLI and real MCAP files."""

from __future__ import annotations

import csv
import math
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.factories import REPO
from tests.foreign_factories import CAMERA, OFF_TRACK, SPEED, STEERING, steering_rad, write_ros2_bag
from workbench.io import read_frame_table

FIXTURES = REPO / "sample_logs" / "foreign"
runner = CliRunner()


def _ingest(*args) -> object:
    result = runner.invoke(app, ["ingest", *map(str, args), "-q"])
    return result


def _ok(*args):
    result = _ingest(*args)
    assert result.exit_code == 0, result.output
    return result


def _said(result) -> str:
    """The output with rich's line wrapping undone."""
    return " ".join(result.output.split())


def _strictly_increasing(table) -> bool:
    return bool(np.all(np.diff(table.df["t_ns"].to_numpy()) > 0))


# -- Donkey Car tub ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kind", "fixture", "image"),
    [
        ("donkey", "donkey-tub", "images/1_cam_image_array_.jpg"),
        ("udacity-gym", "udacity-gym", "image/image_00000001734000000000.jpg"),
    ],
)
def test_a_folder_named_like_an_image_is_named_a_folder(tmp_path, kind, fixture, image):
    """N32 (issue #33): it read "image ... not found"."""
    copy = tmp_path / fixture
    shutil.copytree(FIXTURES / fixture, copy)
    (copy / image).unlink()
    (copy / image).mkdir()
    result = _ingest(kind, copy, "--out", tmp_path / "o", "--split-sessions")
    assert result.exit_code == 1, result.output
    assert f"{copy / image} is a folder, expected an image file" in _said(result)
    assert "not found" not in _said(result)


def test_donkey_two_sessions_need_the_flag(tmp_path):
    result = _ingest("donkey", FIXTURES / "donkey-tub", "--out", tmp_path / "t.mcap")
    assert result.exit_code == 1
    assert (
        "catalog_1.catalog: line 2 (record 4): a second recording session starts here (the "
        "session id changes from " in _said(result)
    )
    assert "--split-sessions" in result.output
    assert not (tmp_path / "t.mcap").exists()


def test_donkey_split_sessions_skips_the_deleted_record(tmp_path):
    out = tmp_path / "logs"
    _ok("donkey", FIXTURES / "donkey-tub", "--out", out, "--split-sessions")
    assert sorted(p.name for p in out.iterdir()) == ["donkey-tub-1.mcap", "donkey-tub-2.mcap"]
    first, second = (read_frame_table(out / f"donkey-tub-{k}.mcap") for k in (1, 2))
    # records 0-3 are session 0 and record 2 is deleted; records 4-6 are session 1
    assert (first.n_frames, second.n_frames) == (3, 3)
    assert first.df["steering"].to_list() == pytest.approx([-0.3, -0.2, 0.0])
    assert second.df["steering"].to_list() == pytest.approx([0.1, 0.2, 0.3])
    assert first.df["cte"].to_list() == pytest.approx([0.0, 0.25, 0.75])
    assert first.df["throttle"].to_list() == pytest.approx([0.3] * 3)
    assert _strictly_increasing(first) and _strictly_increasing(second)
    assert first.df["t_ns"][0] == 0 == second.df["t_ns"][0]
    info = first.simulation
    assert info.origin == "donkey-tub"
    assert info.extra["deleted_records"] == 1
    assert info.extra["session_id"].endswith("_0")
    assert "+ = right" in info.extra["steering_convention"]
    assert not first.has_off_track  # the tub has no off-track flag


def test_donkey_off_track_from_cte(tmp_path):
    out = tmp_path / "logs"
    _ok("donkey", FIXTURES / "donkey-tub", "--out", out, "--split-sessions", "--off-track-cte", 1.2)
    second = read_frame_table(out / "donkey-tub-2.mcap")
    assert second.df["off_track"].to_list() == [False, True, True]  # cte 1.0, 1.25, 1.5
    assert second.simulation.extra["off_track_rule"] == "|cte| > 1.2 m"


def test_donkey_missing_image_names_catalog_line(tmp_path):
    tub = tmp_path / "tub"
    shutil.copytree(FIXTURES / "donkey-tub", tub)
    (tub / "images" / "5_cam_image_array_.jpg").unlink()
    result = _ingest("donkey", tub, "--out", tmp_path / "logs", "--split-sessions")
    assert result.exit_code == 1
    assert "catalog_1.catalog: line 3: image '5_cam_image_array_.jpg' not found" in (_said(result))
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_donkey_pilot_mode_takes_the_pilots_angle(tmp_path):
    tub = tmp_path / "tub"
    shutil.copytree(FIXTURES / "donkey-tub", tub)
    catalog = tub / "catalog_0.catalog"
    lines = catalog.read_text().splitlines()
    lines[0] = lines[0].replace('"user/mode": "user"', '"user/mode": "local", "pilot/angle": 0.9')
    lines[1] = lines[1].replace('"user/mode": "user"', '"user/mode": "local"')
    catalog.write_text("\n".join(lines) + "\n")
    result = _ingest("donkey", tub, "--out", tmp_path / "logs", "--split-sessions")
    assert result.exit_code == 1
    assert "line 2: user/mode 'local' applies pilot/angle, which the record lacks" in (
        _said(result)
    )
    lines[1] = lines[1].replace('"user/mode": "local"', '"user/mode": "user"')
    catalog.write_text("\n".join(lines) + "\n")
    _ok("donkey", tub, "--out", tmp_path / "logs", "--split-sessions")
    assert read_frame_table(tmp_path / "logs" / "tub-1.mcap").df["steering"][0] == 0.9


def test_the_input_is_never_modified(tmp_path):
    tub = tmp_path / "tub"
    shutil.copytree(FIXTURES / "donkey-tub", tub)
    before = {p: p.read_bytes() for p in tub.rglob("*") if p.is_file()}
    result = _ingest("donkey", tub, "--out", tub / "manifest.json", "--force")
    assert result.exit_code != 0
    assert {p: p.read_bytes() for p in tub.rglob("*") if p.is_file()} == before


# -- udacity-gym ---------------------------------------------------------------------------------


def test_udacity_gym_frames_units_and_off_track(tmp_path):
    out = tmp_path / "gym.mcap"
    _ok("udacity-gym", FIXTURES / "udacity-gym", "--out", out, "--off-track-cte", 0.25)
    table = read_frame_table(out)
    assert table.n_frames == 5
    assert table.df["t_ns"].to_list() == [i * 50_000_000 for i in range(5)]
    assert table.df["steering"].to_list() == pytest.approx([-0.1, -0.05, 0.0, 0.05, 0.1])
    assert table.df["speed"].to_list() == pytest.approx([18, 19, 20, 21, 22])
    assert table.df["throttle"].to_list() == pytest.approx([0.25] * 5)
    assert table.df["off_track"].to_list() == [False, False, False, True, True]
    info = table.simulation
    assert info.origin == "udacity-gym" and info.fps == 20.0
    assert info.extra["speed_unit"].startswith("km/h")
    assert info.extra["info_json"] == {"events": [], "episode_metrics": None}


def _two_gym_sessions(tmp_path, gap_ms: int):
    folder = tmp_path / "gym"
    shutil.copytree(FIXTURES / "udacity-gym", folder)
    with open(folder / "log.csv", newline="") as handle:
        rows = list(csv.reader(handle))
    for row in rows[1:]:  # a second episode appended by the same callback
        t = int(row[0]) + gap_ms
        name = f"image_{t:020d}.jpg"
        shutil.copy(folder / "image" / row[10], folder / "image" / name)
        rows.append([str(t), *row[1:10], name, *row[11:]])
    with open(folder / "log.csv", "w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    return folder


def test_udacity_gym_sessions_by_the_udacity_rule(tmp_path):
    folder = _two_gym_sessions(tmp_path, 60_000)
    result = _ingest("udacity-gym", folder, "--out", tmp_path / "one.mcap")
    assert result.exit_code == 1
    assert (
        "line 7: a second recording session starts here (the time jumps forward by 59.8 s, "
        "more than --session-gap 10 s" in _said(result)
    )
    out = tmp_path / "logs"
    _ok("udacity-gym", folder, "--out", out, "--split-sessions")
    assert [read_frame_table(out / f"gym-{k}.mcap").n_frames for k in (1, 2)] == [5, 5]
    _ok("udacity-gym", folder, "--out", tmp_path / "kept.mcap", "--session-gap", 120)
    assert read_frame_table(tmp_path / "kept.mcap").n_frames == 10


def test_udacity_gym_bad_value_names_the_line(tmp_path):
    folder = tmp_path / "gym"
    shutil.copytree(FIXTURES / "udacity-gym", folder)
    text = (folder / "log.csv").read_text().replace(",18.0,", ",fast,")
    (folder / "log.csv").write_text(text)
    result = _ingest("udacity-gym", folder, "--out", tmp_path / "o.mcap")
    assert result.exit_code == 1
    assert "log.csv: line 2: 'speed': expected a number, got 'fast'" in result.output


# -- ROS 2 bags ----------------------------------------------------------------------------------


def _ros2(bag, out, *extra):
    return _ingest("ros2", bag, "--out", out, "--camera", CAMERA, "--steering", STEERING, *extra)


def test_ros2_fixture_aligns_topics_by_time(tmp_path):
    out = tmp_path / "bag.mcap"
    result = _ros2(FIXTURES / "ros2-bag", out, "--speed", SPEED, "--off-track", OFF_TRACK)
    assert result.exit_code == 0, result.output
    table = read_frame_table(out)
    assert table.n_frames == 20
    assert table.df["t_ns"].to_list() == [i * 50_000_000 for i in range(20)]
    # steering at 50 Hz from 10 ms before frame 0 (t_k = 20 k - 10 ms): frame i (50 i ms) holds
    # the latest message at or before it, k = floor((50 i + 10) / 20)
    held_ms = [20 * ((50 * i + 10) // 20) - 10 for i in range(20)]
    expected = [-steering_rad(t / 1000) / math.radians(25) for t in held_ms]
    assert table.df["steering"].to_list() == pytest.approx(expected, abs=1e-6)
    assert table.df["speed"].to_list() == [5.0 + (i * 50) // 100 for i in range(20)]
    assert table.df["off_track"].to_list() == [i >= 15 for i in range(20)]
    assert table.simulation.extra["image_formats"] == ["bgr8; jpeg compressed bgr8"]
    assert table.simulation.origin == "ros2-bag"


def test_ros2_map_file_and_late_topics(tmp_path):
    bag = write_ros2_bag(tmp_path / "late", frames=8, steering_delay_s=0.12, storage="sqlite3")
    topics = tmp_path / "topics.toml"
    topics.write_text(
        f'camera = "{CAMERA}"\nsteering = "{STEERING}:data"\nsteering_unit = "normalised"\n'
    )
    out = tmp_path / "late.mcap"
    _ok("ros2", bag, "--out", out, "--map", topics)
    table = read_frame_table(out)
    # frames at 0, 50, 100 ms come before the first steering message (110 ms, then every
    # 20 ms): skipped; the frame at 150 ms holds the message of 150 ms, already normalised
    assert table.n_frames == 5
    assert table.simulation.extra["frames_before_every_topic"] == 3
    assert table.df["steering"][0] == pytest.approx(-steering_rad(0.15), abs=1e-6)


def test_ros2_errors_name_the_topic(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", frames=4)
    result = _ros2(bag, tmp_path / "o.mcap", "--speed", "/nope")
    assert result.exit_code == 1
    assert "no topic /nope in the bag" in result.output
    result = _ingest("ros2", bag, "--out", tmp_path / "o.mcap", "--camera", STEERING,
                     "--steering", STEERING)  # fmt: skip
    assert "is std_msgs/msg/Float32, expected sensor_msgs/msg/CompressedImage" in (_said(result))
    result = _ros2(bag, tmp_path / "o.mcap", "--speed", f"{SPEED}:linear.x")
    assert "message has no field 'linear'" in result.output
    result = _ros2(bag, tmp_path / "o.mcap", "--max-steering-angle", 1)
    assert "beyond full lock (1 degrees)" in result.output
    slow = write_ros2_bag(tmp_path / "slow", frames=4, steering_hz=5)
    result = _ros2(slow, tmp_path / "o.mcap", "--max-hold", 0.1)
    # steering every 200 ms from -100 ms: the frame at 50 ms holds the value of -100 ms
    assert "topic /camera/compressed at t=1700000000050000000 ns: the latest /steering message" in (
        _said(result)
    )
    assert "is 0.150 s old, more than --max-hold 0.1 s" in _said(result)
    result = _ingest("ros2", bag, "--out", tmp_path / "o.mcap", "--camera", CAMERA)
    assert result.exit_code == 2 and "needs a steering topic" in result.output
    assert not (tmp_path / "o.mcap").exists()
