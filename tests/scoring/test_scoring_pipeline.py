"""`workbench score` end to end through real MCAP files: derived logs, resume, bad input, CLI."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.factories import make_jpeg, make_simulation, rerun_mcap_check, write_log
from workbench.cli.main import app
from workbench.errors import LogFormatError, MissingChannelError
from workbench.io import LogReader, LogWriter, SimulationInfo, read_frame_table, sha256_file
from workbench.io import channels as ch
from workbench.io.metadata import decode_record
from workbench.pipeline.score import ScoreOptions, score_logs, stage_rates
from workbench.scoring import parse_scorer_spec


def messages(path, skip_prefixes=()):
    with LogReader(path) as log:
        return [
            (
                c.topic,
                s.name if s else "",
                s.encoding if s else "",
                bytes(s.data) if s else b"",
                c.message_encoding,
                dict(c.metadata),
                m.log_time,
                m.publish_time,
                bytes(m.data),
            )
            for s, c, m in log.iter_raw()
            if not c.topic.startswith(skip_prefixes)
        ]


def test_derived_log_copies_every_message_byte_for_byte_and_adds_the_scores(
    specs, tiny_log, tmp_path
):
    before = sha256_file(tiny_log)
    chosen = [specs["deep_ensemble"], specs["mc_dropout"], specs["thirdeye"]]
    [result] = score_logs([tiny_log], chosen, ScoreOptions(out_dir=tmp_path / "out", batch_size=4))
    assert sha256_file(tiny_log) == before  # input untouched
    derived = result.output
    assert derived == (tmp_path / "out" / "sim.mcap").resolve()
    assert result.computed == ["de3", "mcd_s4", "thirdeye_avg", "thirdeye_avg_grad"]
    check = rerun_mcap_check(derived)
    assert check.returncode == 0, check.stdout + check.stderr
    assert messages(
        derived, skip_prefixes=(ch.UNCERTAINTY_PREFIX, ch.ATTENTION_PREFIX)
    ) == messages(tiny_log)

    table = read_frame_table(derived)
    source_table = read_frame_table(tiny_log)
    assert table.df.select(source_table.df.columns).equals(source_table.df)
    assert set(table.score_labels) == {"de3", "mcd_s4", "thirdeye_avg", "thirdeye_avg_grad"}
    for column in (
        "score:de3",
        "score:de3:mean",
        "score:de3:variance",
        "score:de3:std",
        "score:de3:n_samples",
        "score:mcd_s4:variance",
    ):
        assert table.df[column].null_count() == 0, column
    np.testing.assert_array_equal(table.df["score:de3"], table.df["score:de3:variance"])
    assert (table.df["score:mcd_s4:n_samples"] == 4).all()
    assert table.df["score:thirdeye_avg_grad"][0] == 0.0

    record = table.scorers["de3"]
    assert record["scorer"] == "deep_ensemble" and record["config"]["ddof"] == 0
    assert record["source_sha256"] == before
    assert len(record["model_sha256"]) == 3 and all(
        len(v) == 64 for v in record["model_sha256"].values()
    )
    assert table.scorers["thirdeye_avg_grad"]["config"]["output"] == "avg_grad"
    with LogReader(derived) as log:
        source = log.metadata()[ch.SOURCE_METADATA]
    assert source["sha256"] == before and source["path"] == str(tiny_log.resolve())


def test_resume_skips_what_is_done_keeps_other_scorers_and_force_recomputes(
    specs, tiny_log, tmp_path
):
    options = ScoreOptions(out_dir=tmp_path / "out", batch_size=5)
    [first] = score_logs([tiny_log], [specs["deep_ensemble"]], options)
    stamp = first.output.stat().st_mtime_ns
    [again] = score_logs([tiny_log], [specs["deep_ensemble"]], options)
    assert again.computed == [] and again.skipped == ["de3"] and again.status == "up to date"
    assert first.output.stat().st_mtime_ns == stamp
    de3 = read_frame_table(first.output).df["score:de3"]

    [more] = score_logs([tiny_log], [specs["deep_ensemble"], specs["selforacle"]], options)
    assert more.computed == ["selforacle"] and more.skipped == ["de3"]
    table = read_frame_table(more.output)
    assert set(table.score_labels) == {"de3", "selforacle"} and set(table.scorers) == {
        "de3",
        "selforacle",
    }
    assert table.df["score:de3"].equals(de3)
    assert rerun_mcap_check(more.output).returncode == 0

    # another configuration of the same label is recomputed; force recomputes everything
    other = parse_scorer_spec(f"deep_ensemble:model={specs['deep_ensemble'].config.model},ddof=1")
    [changed] = score_logs([tiny_log], [other], options)
    assert changed.computed == ["de3"] and changed.kept == ["selforacle"]
    np.testing.assert_allclose(read_frame_table(changed.output).df["score:de3"], de3 * 3 / 2)
    [forced] = score_logs(
        [tiny_log], [other, specs["selforacle"]], ScoreOptions(out_dir=tmp_path / "out", force=True)
    )
    assert forced.computed == ["de3", "selforacle"]


def test_scores_only_sidecar_holds_scores_and_a_reference(specs, tiny_log, tmp_path):
    [result] = score_logs(
        [tiny_log],
        [specs["deep_ensemble"]],
        ScoreOptions(out_dir=tmp_path / "out", scores_only=True),
    )
    assert result.output.name == "sim.scores.mcap"
    assert result.output.stat().st_size < tiny_log.stat().st_size
    with LogReader(result.output) as log:
        assert set(log.topics()) == {"/uncertainty/de3"}
        assert log.topics()["/uncertainty/de3"].message_count == 10
        meta = log.metadata()
        assert log.simulation().name == "sim"
    assert meta[ch.SOURCE_METADATA]["sha256"] == sha256_file(tiny_log)
    assert (
        decode_record(meta["scorer:de3"], "workbench.ScorerMetadata")["scorer"] == "deep_ensemble"
    )
    assert rerun_mcap_check(result.output).returncode == 0


def test_info_describes_a_sidecar_and_its_source(specs, tiny_log, tmp_path):
    import json

    out = tmp_path / "[out]"  # a folder name that rich would take for markup
    [sidecar] = score_logs(
        [tiny_log], [specs["deep_ensemble"]], ScoreOptions(out_dir=out, scores_only=True)
    )
    [derived] = score_logs([tiny_log], [specs["deep_ensemble"]], ScoreOptions(out_dir=out))
    shown = CliRunner().invoke(app, ["info", str(sidecar.output), str(derived.output)])
    assert shown.exit_code == 0, shown.output
    assert f"{sidecar.output}  (" in shown.output and "scores-only sidecar)" in shown.output
    assert f"source {tiny_log}  (sha256 {sha256_file(tiny_log)[:12]}" in shown.output
    assert "10 frames scored" in shown.output and "failures: see the source log" in shown.output
    assert "/uncertainty/de3" in shown.output and "scorer de3: deep_ensemble" in shown.output
    assert f"{derived.output}  (" in shown.output and "derived log)" in shown.output
    as_json = CliRunner().invoke(app, ["info", "--json", str(sidecar.output)])
    [summary] = json.loads(as_json.output)
    assert summary["kind"] == "scores-only sidecar" and summary["frames"] == 10
    assert summary["source"] == {"path": str(tiny_log), "sha256": sha256_file(tiny_log)}
    assert summary["failures"] is None and set(summary["scorers"]) == {"de3"}


def test_info_on_a_sidecar_notices_that_its_source_changed_or_went(specs, tiny_log, tmp_path):
    """N31: a sidecar's scores describe the frames of the file it was scored from."""
    import json

    [sidecar] = score_logs(
        [tiny_log], [specs["deep_ensemble"]], ScoreOptions(out_dir=tmp_path / "o", scores_only=True)
    )

    def info():
        shown = CliRunner().invoke(app, ["info", str(sidecar.output)])
        as_json = CliRunner().invoke(app, ["info", "--json", str(sidecar.output)])
        assert shown.exit_code == 0 and as_json.exit_code == 0, shown.output
        return " ".join(shown.output.split()), json.loads(as_json.output)[0]["source_check"]

    text, check = info()
    assert "warning" not in text and check == {"state": "same", "sha256": sha256_file(tiny_log)}
    write_log(tiny_log, make_simulation(n_frames=10, image_shape=(40, 80), name="sim", seed=5))
    text, check = info()
    assert check == {"state": "changed", "sha256": sha256_file(tiny_log)}
    assert "warning: the source log has changed since it was scored" in text
    assert (
        f"sha256 now {sha256_file(tiny_log)[:12]}" in text and "score the source log again" in text
    )
    tiny_log.unlink()
    text, check = info()
    assert check == {"state": "missing", "sha256": None}
    assert "warning: the source log is not there any more" in text


def test_thirdeye_attention_maps_as_an_image_channel(models, tiny_log, tmp_path):
    spec = parse_scorer_spec(f"thirdeye:model={models['member']},smooth_samples=2,maps=1,label=te")
    [result] = score_logs([tiny_log], [spec], ScoreOptions(out_dir=tmp_path / "out"))
    with LogReader(result.output) as log:
        assert log.topics()["/attention/te_avg"].message_count == 10
        batch = next(log.iter_camera(topic="/attention/te_avg"))
        assert batch.decode().shape == (10, 80, 160, 3)
    assert rerun_mcap_check(result.output).returncode == 0


def test_a_log_without_camera_is_refused(specs, tmp_path):
    path = tmp_path / "nocam.mcap"
    with LogWriter(
        path, SimulationInfo(name="n", benchmark="b", role="nominal", origin="test")
    ) as log:
        log.scalar(ch.STEERING, 0, 0.1)
    with pytest.raises(MissingChannelError, match="/camera/front"):
        score_logs([path], [specs["deep_ensemble"]], ScoreOptions(out_dir=tmp_path / "out"))
    assert not (tmp_path / "out" / "nocam.mcap").exists()


def test_a_corrupt_jpeg_names_its_frame_and_leaves_no_output(specs, tmp_path):
    path = tmp_path / "corrupt.mcap"
    with LogWriter(
        path, SimulationInfo(name="c", benchmark="b", role="nominal", origin="test")
    ) as log:
        for i in range(6):
            log.camera(i * 50_000_000, b"not a jpeg at all" if i == 4 else make_jpeg(i, 40, 80))
    with pytest.raises(LogFormatError, match="frame 4"):
        score_logs(
            [path], [specs["deep_ensemble"]], ScoreOptions(out_dir=tmp_path / "out", batch_size=4)
        )
    out = tmp_path / "out"
    assert not out.exists() or not list(out.iterdir())  # no output, not even a temporary file


@pytest.mark.parametrize("batch_size", [64, 1])
def test_a_frame_of_another_size_is_named_with_its_size_at_any_batch_size(
    models, tmp_path, batch_size
):
    path = tmp_path / "two sizes.mcap"
    with LogWriter(
        path, SimulationInfo(name="t", benchmark="b", role="nominal", origin="test")
    ) as log:
        for i in range(6):
            log.camera(i * 50_000_000, make_jpeg(i, 32, 64) if i == 4 else make_jpeg(i, 40, 80))
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app,
        ["score", str(path), "--scorer", f"deep_ensemble:model={models['ensemble']}"]
        + ["--out", str(out), "--batch-size", str(batch_size), "--quiet"],
    )
    assert result.exit_code == 1, result.output
    message = " ".join(result.output.split())
    assert "frame 4: image is 64x32 pixels, but frame 0 is 80x40" in message
    assert "ValueError" not in result.output
    assert not out.exists() or not list(out.iterdir())


def test_a_link_loop_as_input_or_output_folder_is_named(specs, tiny_log, tmp_path):
    """N25: not the bare RuntimeError of Path.resolve."""
    import os

    from workbench.errors import OutputError

    os.symlink("loop.mcap", tmp_path / "loop.mcap")
    os.symlink("self", tmp_path / "self")
    with pytest.raises(LogFormatError, match="loop.mcap: symbolic link loop"):
        score_logs([tmp_path / "loop.mcap"], [specs["deep_ensemble"]], ScoreOptions(tmp_path))
    with pytest.raises(OutputError, match=f"symbolic link loop at {tmp_path / 'self'}"):
        score_logs([tiny_log], [specs["deep_ensemble"]], ScoreOptions(tmp_path / "self" / "o"))


def test_an_interrupted_run_keeps_the_logs_finished_before_it(specs, tiny_log, tmp_path):
    bad = tmp_path / "in" / "zz-corrupt.mcap"
    with LogWriter(
        bad, SimulationInfo(name="z", benchmark="b", role="nominal", origin="test")
    ) as log:
        for i in range(3):
            log.camera(i * 50_000_000, b"not a jpeg" if i == 2 else make_jpeg(i, 40, 80))
    out = tmp_path / "out"
    with pytest.raises(LogFormatError, match="frame 2"):
        score_logs([tiny_log, bad], [specs["deep_ensemble"]], ScoreOptions(out_dir=out))
    assert sorted(p.name for p in out.iterdir()) == ["sim.mcap"]  # the first log is done
    [again] = score_logs([tiny_log], [specs["deep_ensemble"]], ScoreOptions(out_dir=out))
    assert again.status == "up to date"


def test_output_over_the_input_is_refused(specs, tiny_log):
    from workbench.errors import SettingError

    with pytest.raises(SettingError, match="overwrite the input"):
        score_logs([tiny_log], [specs["deep_ensemble"]], ScoreOptions(out_dir=tiny_log.parent))


def test_cli_scores_and_reports(specs, models, tiny_log, tmp_path):
    runner = CliRunner()
    out = tmp_path / "cli"
    args = [
        "score",
        str(tiny_log),
        "--scorer",
        f"deep_ensemble:model={models['ensemble']}",
        "--scorer",
        f"mc_dropout:model={models['mcd']},samples=3",
        "--out",
        str(out),
        "--quiet",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "de3, mcd_s3" in result.output
    assert set(read_frame_table(out / "sim.mcap").score_labels) == {"de3", "mcd_s3"}
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "up to date: de3, mcd_s3" in again.output


def test_cli_unknown_scorer_lists_the_known_ones(tiny_log, tmp_path):
    result = CliRunner().invoke(
        app, ["score", str(tiny_log), "--scorer", "magic", "--out", str(tmp_path)]
    )
    assert result.exit_code == 2  # a usage error: the name was typed wrong
    # every registered scorer, in name order (the single-pass ones among the paper's)
    known = "deep_ensemble, feature_knn, feature_mahalanobis, laplace, mc_dropout, metamorphic"
    assert "unknown scorer 'magic'" in result.output
    assert f"{known}, selforacle, thirdeye" in result.output


def test_two_inputs_one_output_each(specs, tmp_path):
    logs = [
        write_log(
            tmp_path / f"in/s{i}.mcap",
            make_simulation(n_frames=4, image_shape=(40, 80), name=f"s{i}", seed=i),
        )
        for i in range(2)
    ]
    results = score_logs(logs, [specs["selforacle"]], ScoreOptions(out_dir=tmp_path / "out"))
    assert [r.output.name for r in results] == ["s0.mcap", "s1.mcap"]
    assert [read_frame_table(r.output).simulation.name for r in results] == ["s0", "s1"]


def test_scorers_sharing_one_decode_give_the_scores_each_gives_alone(specs, tiny_log, tmp_path):
    chosen = [specs[name] for name in ("deep_ensemble", "mc_dropout", "thirdeye", "selforacle")]
    [together] = score_logs(
        [tiny_log], chosen, ScoreOptions(out_dir=tmp_path / "all", batch_size=3)
    )
    joint = read_frame_table(together.output).df
    for spec in chosen:
        [alone] = score_logs([tiny_log], [spec], ScoreOptions(tmp_path / spec.label, batch_size=3))
        single = read_frame_table(alone.output).df
        columns = [c for c in single.columns if c.startswith("score:")]
        assert columns and joint.select(columns).equals(single.select(columns)), spec.label
    # wall seconds of every stage: read and decode once, each scorer, the write
    labels = [spec.label for spec in chosen]
    assert list(together.stage_seconds) == ["read", "decode", *labels, "write"]
    assert all(seconds > 0 for seconds in together.stage_seconds.values())
    rates = stage_rates([together])
    assert rates["decode"] == together.n_frames / together.stage_seconds["decode"]


def test_a_scorer_cannot_change_the_frames_the_next_one_sees(tiny_log, tmp_path, monkeypatch):
    from tests.scoring.test_score_concurrent import BRIGHTNESS
    from workbench.scoring import REGISTRY

    monkeypatch.setitem(REGISTRY, BRIGHTNESS.name, BRIGHTNESS)
    seen = []
    spec = parse_scorer_spec("brightness")
    built = spec.build(None)
    real_score = built.score

    def recording_score(frames):
        seen.append(frames.flags.writeable)
        return real_score(frames)

    monkeypatch.setattr(type(spec), "build", lambda self, root=None: built)
    monkeypatch.setattr(built, "score", recording_score)
    score_logs([tiny_log], [spec], ScoreOptions(out_dir=tmp_path))
    assert seen and not any(seen)  # read-only: writing into them raises


class RecordingPool:
    """A distributed executor's interface, run in order here, recording the task order."""

    name = "processes"
    parallel = True

    def __init__(self):
        self.order = []

    def map(self, fn, tasks, weights, advance=None, on_result=None):
        results = []
        for i, args in enumerate(tasks):
            self.order.append((args[0].rsplit("/", 1)[-1], [spec.label for spec in args[1]]))
            results.append(fn(*args))
            on_result(i, results[-1])
        return results


def test_a_distributed_executor_gets_the_longest_tasks_first(specs, tmp_path, monkeypatch):
    import workbench.distributed
    from workbench.scoring import ScorerSpec

    logs = [
        write_log(tmp_path / f"in/{name}.mcap", make_simulation(n_frames=n, image_shape=(40, 80)))
        for name, n in (("short", 4), ("long", 6))
    ]
    pool = RecordingPool()
    monkeypatch.setattr(workbench.distributed, "make_executor", lambda *args: pool)
    built, build = [], ScorerSpec.build
    monkeypatch.setattr(ScorerSpec, "build", lambda spec, root=None: built.append(
        (len(pool.order), spec.label)) or build(spec, root))  # fmt: skip
    chosen = [specs["deep_ensemble"], specs["thirdeye"]]  # 3 passes a frame; 3 x (fwd + bwd)
    results = score_logs(logs, chosen, ScoreOptions(out_dir=tmp_path / "out"))
    # the order comes from the specs: no scorer is built before the first task runs
    assert built and min(tasks_started for tasks_started, _label in built) == 1
    assert pool.order == [
        ("long.mcap", ["thirdeye"]),
        ("short.mcap", ["thirdeye"]),
        ("long.mcap", ["de3"]),
        ("short.mcap", ["de3"]),
    ]  # one scorer a task, so that workers run them side by side
    assert [r.computed for r in results] == [["de3", "thirdeye_avg", "thirdeye_avg_grad"]] * 2
    [alone] = score_logs(logs[:1], chosen, ScoreOptions(out_dir=tmp_path / "local"))
    local, pooled = (read_frame_table(r.output).df for r in (alone, results[0]))
    assert local.equals(pooled)


def test_the_cost_estimate_of_every_scorer_equals_its_built_flops(specs, tmp_path):
    from tests.scoring.scoring_factories import dave2
    from workbench.models.dave2 import Dave2Config
    from workbench.models.fitted_heads import save_fitted_head

    driver = {"driver": {"config": Dave2Config().to_dict()}}
    laplace = save_fitted_head(
        tmp_path / "laplace", dave2(0), {"covariance": np.eye(11)},
        {"architecture": "laplace", **driver},
    )  # fmt: skip
    knn = save_fitted_head(
        tmp_path / "knn", dave2(0), {"features": np.random.default_rng(0).random((7, 10))},
        {"architecture": "feature_knn", **driver},
    )  # fmt: skip
    chosen = [
        *specs.values(),
        parse_scorer_spec(f"laplace:model={laplace}"),
        parse_scorer_spec(f"feature_knn:model={knn},k=2"),
        parse_scorer_spec(f"feature_mahalanobis:model={knn}"),
        parse_scorer_spec("metamorphic"),
        parse_scorer_spec(f"deep_ensemble:model={specs['deep_ensemble'].config.model},members=2"),
    ]
    for spec in chosen:
        built = spec.build().flops_per_frame()
        assert spec.estimated_flops() == built > 0, spec.label
    # the ensemble's from the member files it selects: 2 of the folder's 3
    assert 3 * chosen[-1].estimated_flops() == 2 * chosen[0].estimated_flops()
