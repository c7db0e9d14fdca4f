"""The shared tests every registered scorer runs through (on a tiny synthetic log)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.io import LogReader
from workbench.scoring import FrameScores, Scorer, scorer_names


def frames_of(path):
    with LogReader(path) as log:
        return np.concatenate([b.decode() for b in log.iter_camera(batch_size=4)])


def run(spec, frames, batch):
    scorer = spec.build()
    scorer.reset()
    parts = {o: [] for o in spec.outputs}
    for start in range(0, len(frames), batch):
        out = scorer.score(frames[start : start + batch])
        assert set(out) == set(spec.outputs)
        for o in spec.outputs:
            parts[o].append(out[o])
    return {o: FrameScores.concat(p) for o, p in parts.items()}


@pytest.mark.parametrize("name", scorer_names())
def test_every_scorer_scores_every_frame_finite_non_negative_and_deterministic(name, specs, tiny_log):
    spec = specs[name]
    frames = frames_of(tiny_log)
    assert isinstance(spec.build(), Scorer)
    first = run(spec, frames, batch=4)
    again = run(spec, frames, batch=4)
    other_batching = run(spec, frames, batch=3)
    for output, result in first.items():
        assert len(result) == len(frames) == 10
        assert np.all(np.isfinite(result.score)) and np.all(result.score >= 0)
        np.testing.assert_array_equal(result.score, again[output].score)
        # seeded per frame: the batch size does not change a frame's score
        np.testing.assert_allclose(result.score, other_batching[output].score, rtol=1e-5, atol=1e-9)
        for values in result.fields().values():
            assert values.shape == (10,) and np.all(np.isfinite(values))


@pytest.mark.parametrize("name", ["mc_dropout", "deep_ensemble"])
def test_stochastic_scorers_report_sample_statistics(name, specs, tiny_log):
    result = run(specs[name], frames_of(tiny_log), batch=5)[""]
    np.testing.assert_array_equal(result.score, result.variance)
    np.testing.assert_allclose(result.std, np.sqrt(result.variance))
    assert result.n_samples == (4 if name == "mc_dropout" else 3)
    assert np.all(result.score > 0)


def test_a_different_seed_gives_different_mc_dropout_scores(models, tiny_log):
    from workbench.scoring import parse_scorer_spec

    frames = frames_of(tiny_log)
    a = run(parse_scorer_spec(f"mc_dropout:model={models['mcd']},samples=4,seed=1"), frames, 10)[""].score
    b = run(parse_scorer_spec(f"mc_dropout:model={models['mcd']},samples=4,seed=2"), frames, 10)[""].score
    assert not np.allclose(a, b)
