"""The process-pool executor gives exactly the local executor's results, and its errors still
name the problem."""

from __future__ import annotations

import pytest

from tests.factories import make_simulation, write_log
from tests.scoring.scoring_factories import tiny_specs, write_models
from workbench.distributed import ProcessExecutor, make_executor
from workbench.errors import ModelError, SettingError
from workbench.io import read_frame_table
from workbench.pipeline.score import ScoreOptions, score_logs
from workbench.scoring import parse_scorer_spec


def _logs(folder, n=2):
    return [
        write_log(
            folder / f"s{i}.mcap",
            make_simulation(n_frames=6, image_shape=(40, 80), name=f"s{i}", seed=i),
        )
        for i in range(n)
    ]


def test_jobs_are_checked_and_only_for_processes():
    assert make_executor("processes", jobs=3).jobs == 3
    assert ProcessExecutor().jobs >= 1
    with pytest.raises(SettingError, match="jobs must be >= 1"):
        make_executor("processes", jobs=0)
    with pytest.raises(SettingError, match="jobs is only for executor processes"):
        make_executor("local", jobs=2)


def test_process_executor_matches_the_local_executor(tmp_path):
    specs = tiny_specs(write_models(tmp_path / "models"))
    logs = _logs(tmp_path / "in")
    chosen = [specs["deep_ensemble"], specs["mc_dropout"], specs["thirdeye"]]
    local = score_logs(logs, chosen, ScoreOptions(out_dir=tmp_path / "local"))
    pooled = score_logs(
        logs, chosen, ScoreOptions(out_dir=tmp_path / "pool", executor="processes", jobs=2)
    )
    for a, b in zip(local, pooled, strict=True):
        assert a.computed == b.computed == ["de3", "mcd_s4", "thirdeye_avg", "thirdeye_avg_grad"]
        left, right = read_frame_table(a.output), read_frame_table(b.output)
        assert left.df.equals(right.df)
        assert left.scorers == right.scorers


def test_an_error_in_a_worker_keeps_its_message(tmp_path):
    [log] = _logs(tmp_path / "in", n=1)
    missing = parse_scorer_spec(f"mc_dropout:model={tmp_path / 'nope.safetensors'}")
    options = ScoreOptions(out_dir=tmp_path / "out", executor="processes", jobs=1)
    with pytest.raises(ModelError, match="nope.safetensors"):
        score_logs([log], [missing], options)


def _fails_like_a_log_without_camera(path: str, progress=None):
    from workbench.errors import MissingChannelError

    raise MissingChannelError(path, "/camera/front", ["/vehicle/cte"])


def test_an_error_raised_in_a_worker_comes_back_with_its_message():
    from workbench.errors import LogFormatError

    executor = ProcessExecutor(jobs=1)
    # MissingChannelError's constructor takes other arguments than the message, so it cannot
    # be rebuilt from its pickle: it comes back as its base class with the same message
    with pytest.raises(LogFormatError, match=r"x\.mcap: no messages on topic '/camera/front'"):
        executor.map(_fails_like_a_log_without_camera, [("x.mcap",)], [1])


class _InterruptedExecutor:
    """A distributed executor (every task at once) that is interrupted after ``tasks`` tasks."""

    name = "interrupted"
    parallel = True

    def __init__(self, tasks: int) -> None:
        self.tasks = tasks

    def map(self, fn, tasks, weights, advance=None, on_result=None):
        for i, args in enumerate(tasks[: self.tasks]):
            on_result(i, fn(*args, progress=None))
        raise KeyboardInterrupt


def test_an_interrupted_distributed_run_keeps_the_logs_it_finished(tmp_path, monkeypatch):
    import workbench.distributed as distributed

    specs = tiny_specs(write_models(tmp_path / "models"))
    chosen = [specs["deep_ensemble"], specs["mc_dropout"]]
    logs = _logs(tmp_path / "in", n=2)
    out = tmp_path / "out"
    # the first log's two tasks and one of the second's finish, then the run is interrupted
    monkeypatch.setattr(distributed, "make_executor", lambda *a: _InterruptedExecutor(3))
    with pytest.raises(KeyboardInterrupt):
        score_logs(logs, chosen, ScoreOptions(out_dir=out, executor="processes"))
    assert (out / "s0.mcap").exists() and not (out / "s1.mcap").exists()
    monkeypatch.undo()
    again = score_logs(logs, chosen, ScoreOptions(out_dir=out))
    assert again[0].computed == [] and again[0].skipped == ["de3", "mcd_s4"]
    assert again[1].computed == ["de3", "mcd_s4"]


def _square(x, progress=None):
    return x * x


def test_results_handed_to_on_result_are_not_also_kept():
    # the executor, not the caller, decides how many results are held: in-process one at a
    # time (score writes a log's output as its last task finishes and frees its maps)
    from workbench.distributed import LocalExecutor

    seen = []
    kept = LocalExecutor().map(
        _square, [(2,), (3,)], [1, 1], on_result=lambda i, r: seen.append((i, r))
    )
    assert seen == [(0, 4), (1, 9)] and kept == [None, None]
    assert LocalExecutor().map(_square, [(2,), (3,)], [1, 1]) == [4, 9]
    assert ProcessExecutor(jobs=1).map(_square, [(3,)], [1], on_result=lambda i, r: None) == [None]
