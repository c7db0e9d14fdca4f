"""Two `score` runs into one --out: each merges its scorer into what the other wrote (under an
advisory lock per derived log), so both scorers survive. And `score` refuses, at the start, a
log whose camera timestamps do not increase."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest
from typer.testing import CliRunner

from tests.factories import REPO, make_jpeg, make_simulation, write_log
from workbench.cli.main import app
from workbench.io import LogWriter, SimulationInfo, read_frame_table
from workbench.io import channels as ch
from workbench.pipeline import score as score_pipeline
from workbench.pipeline.score import ScoreOptions, score_logs
from workbench.scoring import REGISTRY, ScorerEntry, parse_scorer_spec

BRIGHTNESS = ScorerEntry(
    "brightness", "mean brightness, a test scorer", "tests.scoring.dummy_scorer"
)


def test_a_run_that_finishes_second_keeps_the_scorer_the_other_wrote_meanwhile(
    tmp_path, monkeypatch
):
    monkeypatch.setitem(REGISTRY, BRIGHTNESS.name, BRIGHTNESS)
    log = write_log(tmp_path / "in" / "a.mcap", make_simulation(n_frames=12, name="a"))
    out = tmp_path / "out"
    first = parse_scorer_spec("brightness:label=first")
    second = parse_scorer_spec("brightness:label=second,scale=2")
    second_written = threading.Event()
    real_run = score_pipeline.run_scorers

    def slow_first(log_path, specs, *args, **kwargs):
        result = real_run(log_path, specs, *args, **kwargs)
        if specs[0].label == "first":  # the other run plans, scores and writes meanwhile
            assert second_written.wait(60)
        return result

    monkeypatch.setattr(score_pipeline, "run_scorers", slow_first)
    errors = []

    def run(spec, done=None):
        try:
            score_logs([log], [spec], ScoreOptions(out_dir=out))
        except Exception as error:
            errors.append(error)
        if done is not None:
            done.set()

    a = threading.Thread(target=run, args=(first,))
    a.start()
    b = threading.Thread(target=run, args=(second, second_written))
    b.start()
    b.join(60)
    a.join(60)
    assert not errors
    assert sorted(read_frame_table(out / "a.mcap").score_labels) == ["first", "second"]
    assert sorted(p.name for p in out.iterdir()) == ["a.mcap"]  # no lock file left


@pytest.mark.slow
def test_two_processes_scoring_one_log_into_one_folder_keep_both_scorers(tmp_path):
    log = write_log(
        tmp_path / "in" / "a.mcap", make_simulation(n_frames=30, name="a", image_shape=(40, 80))
    )
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", "from cli.main import main; main()", "score", str(log),
             "-s", scorer, "--out", str(out), "-q"],
            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )
        for scorer in ("deep_ensemble:members=2", "mc_dropout:samples=2")
    ]  # fmt: skip
    for run in runs:
        output, _ = run.communicate(timeout=300)
        assert run.returncode == 0, output.decode()
    assert sorted(read_frame_table(out / "a.mcap").score_labels) == ["de2", "mcd_s2"]


def _log_with_camera_times(path, times):
    info = SimulationInfo(name="jumbled", benchmark="b", role="anomalous", origin="test")
    with LogWriter(path, info) as log:
        for i, t in enumerate(times):
            log.camera(t, make_jpeg(i, 40, 80))
            log.flag(ch.OFF_TRACK, t, False)
    return path


def test_score_refuses_camera_timestamps_that_do_not_increase_naming_the_frame(tmp_path):
    log = _log_with_camera_times(tmp_path / "jumbled.mcap", [0, 50, 100, 100, 150])
    result = CliRunner().invoke(
        app, ["score", str(log), "-s", "deep_ensemble", "--out", str(tmp_path / "o"), "-q"]
    )
    assert result.exit_code == 1, result.output
    assert "timestamps must strictly increase; frame 3 at 100 ns follows frame 2" in result.output
    assert not (tmp_path / "o" / "jumbled.mcap").exists()
