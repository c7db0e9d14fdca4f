"""``ingest udacity``: every driving_log.csv variant, path style, timestamp source, bad input."""

from __future__ import annotations

import pytest

from tests.factories import image_name, make_jpeg, rerun_mcap_check, write_udacity_log
from workbench.errors import LogFormatError, SettingError
from workbench.io import LogReader, read_frame_table
from workbench.io.udacity import SCALAR_TOPICS, VARIANTS, normalise_column, timestamp_from_name
from workbench.pipeline.ingest import UdacityIngestConfig, ingest_udacity


def _ingest(folder, out, **config):
    return ingest_udacity(folder, out, UdacityIngestConfig(**config), quiet=True)


@pytest.mark.parametrize("path_style", ["absolute", "relative", "windows"])
def test_original_variant_with_each_path_style(tmp_path, path_style):
    folder = write_udacity_log(tmp_path / "track1-nominal", "original", 10, path_style=path_style)
    out = tmp_path / "out.mcap"
    result = _ingest(folder, out)
    assert (result.frames, result.variant, result.timestamp_source) == (
        10,
        "original",
        "image file names",
    )
    table = read_frame_table(out)
    assert table.simulation.name == "track1-nominal" and table.simulation.role == "nominal"
    assert (
        table.simulation.origin == "udacity-csv"
        and table.simulation.extra["csv_variant"] == "original"
    )
    # names carry ms timestamps 50 ms apart
    assert table.df["t_ns"].to_list() == [i * 50_000_000 for i in range(10)]
    assert table.df["speed"].to_list() == [25.1] * 10
    assert table.df["off_track"].null_count() == 10  # the original variant has no crashed column
    with LogReader(out) as reader:
        jpegs = [j for batch in reader.iter_camera() for j in batch.jpeg]
    assert jpegs == [
        (folder / "IMG" / image_name(i, "timestamped")).read_bytes() for i in range(10)
    ]
    assert rerun_mcap_check(out).returncode == 0


def test_headerless_original(tmp_path):
    folder = write_udacity_log(tmp_path / "run", "original", 6, header=False)
    result = _ingest(
        folder / "driving_log.csv", tmp_path / "o.mcap", benchmark="icse20", role="anomalous"
    )
    assert result.frames == 6
    table = read_frame_table(tmp_path / "o.mcap")
    assert (table.simulation.benchmark, table.simulation.role) == ("icse20", "anomalous")
    assert table.simulation.extra["csv_header"] is False


def test_icse20_variant_maps_crashed_to_off_track(tmp_path):
    folder = write_udacity_log(
        tmp_path / "DAVE2-Track1-Fog", "icse20", 12, names="fork", crashed=[5, 6, 7, 10]
    )
    result = _ingest(folder, tmp_path / "o.mcap")
    assert result.variant == "icse20" and result.failures == 2
    table = read_frame_table(tmp_path / "o.mcap")
    assert table.simulation.role == "anomalous" and table.simulation.track == "track1"
    assert table.df["off_track"].to_list() == [i in (5, 6, 7, 10) for i in range(12)]
    assert table.df["steering"].null_count() == 0


def test_uq21_variant_time_column_spreads_frames_of_a_second(tmp_path):
    # plain image names: timestamps come from the whole-second time column
    folder = write_udacity_log(
        tmp_path / "sim", "uq21", 8, names="plain", seconds_per_row=[3, 3, 3, 3, 4, 4, 5, 5]
    )
    result = _ingest(folder, tmp_path / "o.mcap")
    assert result.timestamp_source == "time column"
    t = read_frame_table(tmp_path / "o.mcap").df["t_ns"].to_list()
    assert t == [
        0,
        250_000_000,
        500_000_000,
        750_000_000,
        1_000_000_000,
        1_500_000_000,
        2_000_000_000,
        2_500_000_000,
    ]
    df = read_frame_table(tmp_path / "o.mcap").df
    assert df["cte"].to_list() == pytest.approx([0.05 * i for i in range(8)])


def test_fps_is_required_without_timestamps_and_used_when_given(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "original", 5, names="plain")
    with pytest.raises(SettingError, match="give the frame rate with fps"):
        _ingest(folder, tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()
    _ingest(folder, tmp_path / "o.mcap", fps=10)
    assert read_frame_table(tmp_path / "o.mcap").df["t_ns"].to_list() == [
        i * 100_000_000 for i in range(5)
    ]


def test_column_names_are_normalised():
    assert normalise_column(" Steering Angle ") == "steering"
    assert normalise_column("FrameId") == "frame_id"
    assert normalise_column("tot_OBEs") == "tot_obes"
    assert (
        timestamp_from_name("center_2016_12_01_13_30_48_287.jpg")
        - timestamp_from_name("center_2016_12_01_13_30_47_287.jpg")
        == 1_000_000_000
    )


# -- bad input ---------------------------------------------------------------------------------


def test_missing_image_is_an_error_unless_skipped(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "original", 6)
    (folder / "IMG" / image_name(3, "timestamped")).unlink()
    out = tmp_path / "o.mcap"
    with pytest.raises(
        LogFormatError, match=r"line 5: image 'center_.*' not found .*--skip-missing-images"
    ):
        _ingest(folder, out)
    assert not out.exists()
    result = _ingest(folder, out, skip_missing_images=True)
    assert (result.frames, result.skipped_images) == (5, 1)


def test_unreadable_image(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "original", 4)
    (folder / "IMG" / image_name(2, "timestamped")).write_bytes(b"not a jpeg")
    with pytest.raises(LogFormatError, match=r"line 4: image center_.*not a JPEG or PNG"):
        _ingest(folder, tmp_path / "o.mcap")
    (folder / "IMG" / image_name(2, "timestamped")).write_bytes(make_jpeg(2)[:-40])
    with pytest.raises(LogFormatError, match="truncated JPEG"):
        _ingest(folder, tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()


def test_malformed_row_names_its_line(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "original", 4)
    csv = folder / "driving_log.csv"
    lines = csv.read_text().splitlines()
    lines[2] = lines[2].replace("0.3", "fast")
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        LogFormatError, match="line 3: column 'throttle': expected a number, got 'fast'"
    ):
        _ingest(folder, tmp_path / "o.mcap")
    lines[2] = "a,b"
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match="line 3: expected 7 fields"):
        _ingest(folder, tmp_path / "o.mcap")


def test_empty_csv_and_unknown_columns(tmp_path):
    folder = tmp_path / "sim"
    folder.mkdir()
    (folder / "driving_log.csv").write_text("")
    with pytest.raises(LogFormatError, match="empty CSV"):
        _ingest(folder, tmp_path / "o.mcap")
    (folder / "driving_log.csv").write_text(
        "center,left,right,steering,throttle,brake,speed,gear\n"
    )
    with pytest.raises(LogFormatError, match="unknown columns: gear"):
        _ingest(folder, tmp_path / "o.mcap")
    empty_folder = tmp_path / "no-csv-here"
    empty_folder.mkdir()
    with pytest.raises(LogFormatError, match="expected a driving_log.csv"):
        _ingest(empty_folder, tmp_path / "o.mcap")


def test_non_monotonic_timestamps_name_the_line(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "original", 5)
    csv = folder / "driving_log.csv"
    lines = csv.read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match="line 5: timestamp .* does not increase after line 4"):
        _ingest(folder, tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()


def test_inputs_are_never_modified(tmp_path):
    folder = write_udacity_log(tmp_path / "sim", "icse20", 6, crashed=[3])
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    _ingest(folder, tmp_path / "o.mcap")
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before


def test_shipped_udacity_example_ingests(tmp_path):
    from tests.factories import REPO

    folder = REPO / "sample_logs" / "udacity-example"
    if not folder.is_dir():
        pytest.skip("sample_logs/udacity-example not generated")
    result = _ingest(folder, tmp_path / "example.mcap")
    assert (result.variant, result.timestamp_source, result.frames, result.failures) == (
        "uq21",
        "image file names",
        120,
        1,
    )
    table = read_frame_table(tmp_path / "example.mcap")
    assert table.measured_fps() == pytest.approx(20.0)
    assert table.df["cte"].null_count() == 0 and table.df["off_track"].sum() > 0


def test_image_checks_accept_jpeg_and_png_and_name_what_is_wrong():
    import cv2
    import numpy as np

    from workbench.io.images import check_image_bytes, image_format

    jpeg = make_jpeg(1)
    png = cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))[1].tobytes()
    check_image_bytes(jpeg, "x")
    check_image_bytes(png, "x")
    assert (image_format(jpeg), image_format(png)) == ("jpeg", "png")
    with pytest.raises(LogFormatError, match="line 3: image a.jpg: truncated JPEG"):
        check_image_bytes(jpeg[:-40], "line 3: image a.jpg")
    with pytest.raises(LogFormatError, match=r"not a JPEG or PNG image \(empty file\)"):
        check_image_bytes(b"", "y")


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_is_recognised_and_its_columns_become_channels(tmp_path, variant):
    """Runs for each entry of VARIANTS, so a new CSV variant is tested once it is added there."""
    columns = VARIANTS[variant]
    folder = write_udacity_log(tmp_path / "sim", variant, 10, crashed=[4, 5])
    result = _ingest(folder, tmp_path / "o.mcap")
    assert (result.variant, result.frames) == (variant, 10)
    df = read_frame_table(tmp_path / "o.mcap").df
    assert df["steering"].null_count() == 0 and df["steering"].abs().max() <= 1
    for column in SCALAR_TOPICS:
        assert (df[column].null_count() == 0) == (column in columns), column
    if "crashed" in columns:
        assert df["off_track"].to_list() == [i in (4, 5) for i in range(10)]
    else:
        assert df["off_track"].null_count() == 10
