"""The Ray executor gives exactly the local executor's results (a local Ray with 2 CPUs)."""

from __future__ import annotations

import pytest

from tests.factories import make_simulation, write_log
from tests.scoring.scoring_factories import tiny_specs, write_models
from workbench.distributed import LocalExecutor, RayExecutor, make_executor
from workbench.errors import SettingError
from workbench.io import read_frame_table
from workbench.pipeline.score import ScoreOptions, score_logs


def test_make_executor_names_the_choices():
    assert isinstance(make_executor("local"), LocalExecutor)
    assert isinstance(make_executor("ray", "auto"), RayExecutor)
    with pytest.raises(SettingError, match="local, processes, ray"):
        make_executor("dask")
    with pytest.raises(SettingError, match="address is only for executor ray"):
        make_executor("local", "auto")


@pytest.mark.ray
@pytest.mark.slow
def test_ray_executor_matches_the_local_executor(tmp_path):
    ray = pytest.importorskip("ray")
    specs = tiny_specs(write_models(tmp_path / "models"))
    logs = [
        write_log(
            tmp_path / "in" / f"s{i}.mcap",
            make_simulation(n_frames=6, image_shape=(40, 80), name=f"s{i}", seed=i),
        )
        for i in range(2)
    ]
    chosen = [specs["deep_ensemble"], specs["mc_dropout"], specs["thirdeye"]]
    local = score_logs(logs, chosen, ScoreOptions(out_dir=tmp_path / "local"))
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    try:
        remote = score_logs(logs, chosen, ScoreOptions(out_dir=tmp_path / "ray", executor="ray"))
    finally:
        ray.shutdown()
    for a, b in zip(local, remote, strict=True):
        assert a.computed == b.computed == ["de3", "mcd_s4", "thirdeye_avg", "thirdeye_avg_grad"]
        left, right = read_frame_table(a.output), read_frame_table(b.output)
        assert left.df.equals(right.df)
        assert left.scorers == right.scorers
