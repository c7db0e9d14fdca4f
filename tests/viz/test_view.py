"""``workbench view``: .rrd files of synthetic derived logs, checked with the rerun CLI."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from workbench.cli.main import app
from workbench.evaluation import fit_gamma_threshold, window_aggregates
from workbench.io import LogReader, channels, read_frame_table
from workbench.pipeline.view import ViewRequest, view
from workbench.viz.recording import build_blueprint, recording_id
from workbench.viz.timeline import ViewConfig
from workbench.viz.viewer import rerun_executable

RERUN = rerun_executable()
CHUNK = re.compile(r"^Chunk\(\S+\) with (\d+) rows \([^)]*\) - (\S+) - data columns: \[(.*)\]$")


def rrd(*args: str | Path) -> str:
    done = subprocess.run(
        [RERUN, "rrd", *map(str, args)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    return done.stdout + done.stderr


def rows_per_entity(path: Path) -> dict[tuple[str, str], int]:
    """(entity, first data column) -> rows, from ``rerun rrd print``."""
    rows: Counter[tuple[str, str]] = Counter()
    for line in rrd("print", path).splitlines():
        match = CHUNK.match(line.strip())
        if match:
            rows[(match.group(2), match.group(3).split()[0])] += int(match.group(1))
    return dict(rows)


def scalar_rows(rows: dict[tuple[str, str], int], entity: str) -> int:
    return rows.get((entity, "Scalars:scalars"), 0)


@pytest.fixture
def anomalous(tmp_path: Path, write_log) -> Path:
    scores = np.r_[np.full(20, 0.1), np.full(5, 2.0), np.full(35, 0.1)]
    return write_log(tmp_path / "anom.mcap", name="anom", scores={"mcd": scores}, attention="te")


@pytest.fixture
def nominal(tmp_path: Path, write_log) -> Path:
    rng = np.random.default_rng(1)
    return write_log(
        tmp_path / "nom.mcap",
        name="nom",
        role="nominal",
        n_frames=100,
        off_track=[],
        scores={"mcd": rng.gamma(2.0, 0.1, 100)},
    )


def test_rrd_holds_every_series_with_the_expected_row_counts(
    tmp_path: Path, anomalous: Path, nominal: Path
) -> None:
    out = tmp_path / "anom.rrd"
    result = view(
        ViewRequest(logs=(anomalous,), mode="save", out=out, config=ViewConfig(confidence=0.99)),
        quiet=True,
    )
    assert "no thresholds for benchmark 'bench'" in result.notes[0]  # no nominal log, no results
    assert "verified without error" in rrd("verify", out)
    rows = rows_per_entity(out)
    assert rows[("/camera/image", "EncodedImage:blob")] == 60
    assert rows[("/camera/attention/te", "EncodedImage:blob")] == 60
    for entity in (
        "/scores/mcd/score",
        "/driving/steering/applied",
        "/driving/steering/mcd",
        "/driving/cte/cte",
    ):
        assert scalar_rows(rows, entity) == 60, entity
    assert (
        scalar_rows(rows, "/driving/cte/left_edge") == 2
        and scalar_rows(rows, "/driving/cte/right_edge") == 2
    )
    assert scalar_rows(rows, "/driving/cte/off_track") == 10  # frames 40..49
    assert scalar_rows(rows, "/scores/mcd/failures") == 1
    assert scalar_rows(rows, "/scores/mcd/threshold") == 0  # nothing to calibrate on
    assert rows[("/timeline/off_track", "StateChange:state")] == 2  # on at 40, reset at 50
    assert (
        rows[("/timeline/detection_window", "StateChange:state")] == 2
    )  # frames 0..19 (0-2 s before 40)
    assert rows[("/events", "TextLog:level")] == 2  # window opens, failure
    stats = rrd("stats", out)
    assert "num_entity_paths" in stats


def test_thresholds_fitted_on_the_nominal_logs_given(
    tmp_path: Path, anomalous: Path, nominal: Path
) -> None:
    out = tmp_path / "both"
    result = view(
        ViewRequest(
            logs=(nominal, anomalous), mode="save", out=out, config=ViewConfig(confidence=0.99)
        ),
        quiet=True,
    )
    assert result.outputs == [out / "nom.rrd", out / "anom.rrd"]
    table = read_frame_table(nominal)
    expected = fit_gamma_threshold(
        window_aggregates(table.df["t_ns"].to_numpy(), table.df["score:mcd"].to_numpy()).value, 0.99
    )
    by_name = {r.name: r for r in result.recordings}
    assert by_name["anom"].thresholds["mcd"].value == pytest.approx(expected.threshold, rel=1e-12)
    assert by_name["anom"].alarm_starts == {"mcd": 1}
    assert by_name["anom"].failures == 1 and by_name["nom"].failures == 0

    # One file per simulation, each holding its recording under the stable id; read back
    # through rerun itself.
    from rerun.chunk import RrdReader

    for name in ("nom", "anom"):
        assert "verified without error" in rrd("verify", out / f"{name}.rrd")
        assert [s.recording_id for s in RrdReader(out / f"{name}.rrd").recordings()] == [
            recording_id(name)
        ]
    reader = RrdReader(out / "anom.rrd")
    (store,) = reader.recordings()
    counts: Counter[str] = Counter()
    blobs: list[bytes] = []
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names or "EncodedImage:blob" in batch.schema.names:
            counts[chunk.entity_path] += chunk.num_rows
        if chunk.entity_path == "/camera/image":
            blobs += [
                bytes(np.asarray(cell, dtype=np.uint8))
                for cell in batch.column("EncodedImage:blob").to_pylist()
                for cell in cell
            ]
            frames = batch.column("frame").to_pylist()
            assert frames == sorted(frames)
    alarms = int((read_frame_table(anomalous).df["score:mcd"] >= expected.threshold).sum())
    assert counts["/scores/mcd/threshold"] == 2
    assert counts["/scores/mcd/alarms"] == alarms == 5
    # The JPEG bytes are the recorded ones, not decoded and re-encoded.
    with LogReader(anomalous) as log:
        recorded = [data for batch in log.iter_camera(64) for data in batch.jpeg]
    assert blobs == recorded


def test_thresholds_from_an_evaluation_results_folder(tmp_path: Path, anomalous: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    pl.DataFrame(
        {
            "scorer": ["mcd", "mcd", "mcd"],
            "benchmark": ["bench", "bench", "other"],
            "confidence": [0.999, 0.999, 0.999],
            "threshold": [1.5, 7.0, 0.01],
            "protocol": ["workbench", "icst2024", "workbench"],
            "aggregation": ["max", "max", "max"],
            "shape": [2.0, 2.0, 2.0],
            "scale": [0.1, 0.1, 0.1],
            "n_windows": [30, 30, 30],
        }
    ).write_parquet(results / "thresholds.parquet")
    out = tmp_path / "r.rrd"
    result = view(ViewRequest(logs=(anomalous,), mode="save", out=out, results=results), quiet=True)
    (rec,) = result.recordings
    assert rec.thresholds["mcd"].value == 1.5  # the corrected protocol by default
    assert "protocol corrected" in rec.thresholds["mcd"].source
    result = view(
        ViewRequest(logs=(anomalous,), mode="save", out=out, results=results, protocol="icst2024"),
        quiet=True,
    )
    assert result.recordings[0].thresholds["mcd"].value == 7.0 and result.recordings[
        0
    ].alarm_starts == {"mcd": 0}


def test_cli_saves_beside_the_log_and_reports(
    tmp_path: Path, anomalous: Path, nominal: Path
) -> None:
    runner = CliRunner()
    done = runner.invoke(app, ["view", str(anomalous), "--quiet", "--half-width", "2.5"])
    assert done.exit_code == 0, done.output
    assert anomalous.with_suffix(".rrd").is_file()
    assert "road half-width 2.5 m (default)" in done.output
    out = tmp_path / "all"
    done = runner.invoke(
        app,
        ["view", str(nominal), str(anomalous), "--save", str(out), "--confidence", "0.95", "-q"],
    )
    assert done.exit_code == 0, done.output
    assert "2 recording(s)" in done.output and "thresholds @ 0.95: mcd" in done.output
    assert sorted(p.name for p in out.iterdir()) == ["anom.rrd", "nom.rrd"]


def test_half_width_from_the_log_metadata(tmp_path: Path, write_log) -> None:
    log = write_log(tmp_path / "w.mcap", extra={"road_half_width_m": 4.0})
    result = view(ViewRequest(logs=(log,), mode="save", out=tmp_path / "w.rrd"), quiet=True)
    assert (result.recordings[0].half_width_m, result.recordings[0].half_width_source) == (
        4.0,
        "metadata extra.road_half_width_m",
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--save", "x.rrd", "--spawn"], "choose one of"),
        (["--save", "x.txt"], "takes an .rrd file or a folder"),
        (["--results", "nowhere"], "no thresholds.parquet"),
        (["--confidence", "1.5"], "confidence must be in (0, 1)"),
    ],
)
def test_cli_usage_errors(tmp_path: Path, anomalous: Path, args: list[str], message: str) -> None:
    done = CliRunner().invoke(app, ["view", str(anomalous), *args])
    assert done.exit_code in (1, 2) and message in done.output, done.output


def test_several_logs_need_a_folder_and_distinct_names(
    tmp_path: Path, anomalous: Path, write_log
) -> None:
    twin = write_log(tmp_path / "twin.mcap", name="anom")
    done = CliRunner().invoke(
        app, ["view", str(anomalous), str(twin), "--save", str(tmp_path / "t.rrd")]
    )
    assert done.exit_code == 2 and "--save takes a folder" in done.output
    done = CliRunner().invoke(
        app, ["view", str(anomalous), str(twin), "--save", str(tmp_path / "t")]
    )
    assert done.exit_code == 2 and "same simulation name" in done.output
    assert not (tmp_path / "t").exists()


def test_a_log_without_camera_is_a_clear_error(tmp_path: Path) -> None:
    from workbench.io import LogWriter, SimulationInfo

    path = tmp_path / "nocam.mcap"
    with LogWriter(
        path, SimulationInfo(name="x", benchmark="b", role="nominal", origin="test")
    ) as log:
        log.scalar(channels.STEERING, 0, 0.0)
    done = CliRunner().invoke(app, ["view", str(path), "--save", str(tmp_path / "x.rrd")])
    assert done.exit_code == 1 and "/camera/front" in done.output
    assert not (tmp_path / "x.rrd").exists()


def test_blueprint_has_one_score_view_per_scorer() -> None:
    import rerun.blueprint as rrb

    blueprint = build_blueprint(["de5", "mcd"], ["te"])
    assert isinstance(blueprint, rrb.Blueprint)

    def views(item):
        if hasattr(item, "origin"):
            yield type(item).__name__, str(item.origin)
        else:
            for child in item.contents:
                yield from views(child)

    assert sorted(views(blueprint.root_container)) == sorted(
        [
            ("Spatial2DView", "/camera"),
            ("TextLogView", "/events"),
            ("TextDocumentView", "/info"),
            ("TimeSeriesView", "/scores/de5"),
            ("TimeSeriesView", "/scores/mcd"),
            ("TimeSeriesView", "/driving/steering"),
            ("TimeSeriesView", "/driving/cte"),
            ("StateTimelineView", "/timeline"),
        ]
    )


def test_the_cli_does_not_import_rerun() -> None:
    code = (
        "import sys, cli.main; "
        "sys.exit(1 if any(m == 'rerun' or m.startswith('rerun.') for m in sys.modules) else 0)"
    )
    assert (
        subprocess.run(
            [sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[2]
        ).returncode
        == 0
    )


def test_attention_maps_are_placed_on_the_rows_the_network_sees() -> None:
    from workbench.models import preprocessing
    from workbench.viz.recording import DAVE2_CROP_OF_160, attention_placement

    assert DAVE2_CROP_OF_160 == (preprocessing.CROP_TOP, preprocessing.CROP_BOTTOM)
    # 160x320 frame, 80x160 map of rows 60..134: twice as wide, 75/80 as high, from row 60.
    assert attention_placement((160, 320), (80, 160)) == ((0.0, 60.0), (2.0, 75 / 80))
    assert attention_placement((24, 48), (24, 48)) == ((0.0, 0.0), (1.0, 1.0))


def test_attention_transform_is_logged(tmp_path: Path, anomalous: Path) -> None:
    from rerun.chunk import RrdReader

    out = tmp_path / "att.rrd"
    view(ViewRequest(logs=(anomalous,), mode="save", out=out), quiet=True)
    (store,) = RrdReader(out).recordings()
    columns = {
        name
        for chunk in RrdReader(out).stream(store=store)
        if chunk.entity_path == "/camera/attention/te"
        for name in chunk.to_record_batch().schema.names
    }
    assert {"EncodedImage:blob", "EncodedImage:opacity", "Transform3D:scale"} <= columns


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp writes them) listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_serve_binds_the_web_viewer_and_grpc_to_localhost_only(
    tmp_path: Path, anomalous: Path
) -> None:
    from urllib.parse import urlparse
    from urllib.request import urlopen

    result = view(ViewRequest(logs=(anomalous,), mode="serve"), quiet=True)
    viewer = result.viewer
    try:
        assert viewer is not None and result.url is not None
        web = urlparse(result.url)
        grpc = urlparse(viewer.grpc_url.replace("rerun+http", "http"))
        assert web.hostname == grpc.hostname == "127.0.0.1"
        with urlopen(f"http://127.0.0.1:{web.port}/", timeout=10) as page:
            assert page.status == 200
        for port in (web.port, grpc.port):
            assert _listening_addresses(port) == {"0100007F"}, port  # 127.0.0.1, nothing else
    finally:
        if viewer is not None:
            viewer.stop()
    assert viewer.process.poll() is not None


@pytest.mark.slow
def test_thresholds_of_workbench_evaluate_match_the_fit_on_the_fly(
    tmp_path: Path, anomalous: Path, nominal: Path
) -> None:
    results = tmp_path / "results"
    done = CliRunner().invoke(
        app,
        [
            "evaluate",
            str(nominal),
            str(anomalous),
            "--out",
            str(results),
            "--confidence",
            "0.99",
            "-q",
        ],
    )
    assert done.exit_code == 0, done.output
    config = ViewConfig(confidence=0.99)
    from_results = view(
        ViewRequest(logs=(anomalous,), out=tmp_path / "a.rrd", results=results, config=config),
        quiet=True,
    )
    fitted = view(
        ViewRequest(logs=(nominal, anomalous), out=tmp_path / "b", config=config), quiet=True
    )
    expected = {r.name: r for r in fitted.recordings}["anom"].thresholds["mcd"].value
    assert from_results.recordings[0].thresholds["mcd"].value == pytest.approx(expected, rel=1e-9)


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("Xvfb") is None
    or not Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json").exists(),
    reason="needs Xvfb and Mesa's software Vulkan driver "
    "(apt-get install xvfb mesa-vulkan-drivers)",
)
def test_spawn_streams_every_recording_to_a_native_viewer(
    tmp_path: Path, anomalous: Path, nominal: Path, monkeypatch
) -> None:
    display = f":{50 + os.getpid() % 40}"
    xvfb = subprocess.Popen(
        ["Xvfb", display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        stderr=subprocess.DEVNULL,
    )
    monkeypatch.setenv("DISPLAY", display)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    monkeypatch.setenv("VK_ICD_FILENAMES", "/usr/share/vulkan/icd.d/lvp_icd.x86_64.json")
    viewer = None
    try:
        time.sleep(1.0)
        result = view(ViewRequest(logs=(nominal, anomalous), mode="spawn"), quiet=True)
        viewer = result.viewer
        assert viewer is not None and viewer.grpc_url.startswith("rerun+http://127.0.0.1:")
        from rerun.experimental import ViewerClient

        client = ViewerClient.connect(viewer.grpc_url)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            state = client.get_state()
            # The blueprint's views appear once the viewer has applied it, after the data.
            if len(state.recordings) == 2 and any(v.origin == "/scores/mcd" for v in state.views):
                break
            time.sleep(0.5)
        assert {r.store_id.rsplit(":", 1)[1] for r in state.recordings} == {
            recording_id("nom"),
            recording_id("anom"),
        }
        assert any(v.origin == "/scores/mcd" for v in state.views)
    finally:
        if viewer is not None:
            viewer.stop()
        xvfb.terminate()
        xvfb.wait(timeout=10)


def test_a_scores_only_sidecar_is_refused_with_what_to_do(tmp_path: Path) -> None:
    from workbench.io import LogWriter, SimulationInfo

    path = tmp_path / "x.scores.mcap"
    with LogWriter(
        path, SimulationInfo(name="x", benchmark="b", role="nominal", origin="test")
    ) as log:
        log.metadata(channels.SOURCE_METADATA, {"path": "runs/x.mcap", "sha256": "0" * 64})
        log.score("mcd", 0, 0.1)
    done = CliRunner().invoke(app, ["view", str(path), "--save", str(tmp_path / "x.rrd")])
    assert done.exit_code == 2 and "scores-only sidecar of runs/x.mcap" in done.output, done.output


def test_scorers_option_keeps_only_the_chosen_channels(tmp_path: Path, write_log) -> None:
    log = write_log(
        tmp_path / "two.mcap",
        scores={"mcd": np.linspace(0, 1, 60), "de5": np.linspace(1, 0, 60)},
        attention="te",
    )
    out = tmp_path / "one.rrd"
    done = CliRunner().invoke(app, ["view", str(log), "--save", str(out), "--scorers", "de5", "-q"])
    assert done.exit_code == 0, done.output
    entities = {entity for entity, _column in rows_per_entity(out)}
    assert "/scores/de5/score" in entities
    assert not any(
        e.startswith(("/scores/mcd", "/driving/steering/mcd", "/camera/attention"))
        for e in entities
    )
    done = CliRunner().invoke(app, ["view", str(log), "--save", str(out), "--scorers", "nope"])
    assert done.exit_code == 2 and "scorers present: de5, mcd" in done.output


def test_view_opens_each_log_once(tmp_path: Path, anomalous: Path, nominal: Path, monkeypatch):
    # one reader per log for its table, attention maps, monitor states and frames: a log on
    # slow shared storage is read once, not once per use (it was opened six times)
    opened: Counter[Path] = Counter()
    init = LogReader.__init__

    def counting(self, path, *args, **kwargs):
        opened[Path(path)] += 1
        init(self, path, *args, **kwargs)

    monkeypatch.setattr(LogReader, "__init__", counting)
    result = view(ViewRequest(logs=(anomalous, nominal), out=tmp_path / "rrd"), quiet=True)
    assert [r.images for r in result.recordings] == [60, 100]
    assert opened == {anomalous: 1, nominal: 1}
