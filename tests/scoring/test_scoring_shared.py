"""The shared tests every registered scorer runs through (on a tiny synthetic log).

Every scorer of the registry is built through the registry alone (its first quick bench case on
random weights), so a newly registered scorer runs here with no edit; the built-in scorers also
run from the tiny checkpoints of the factories.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.scoring.scoring_factories import CHECKPOINT_SCORERS, random_weight_scorer
from workbench.io import LogReader
from workbench.scoring import REGISTRY, BenchableScorer, FrameScores, Scorer, scorer_names


def frames_of(path):
    with LogReader(path) as log:
        return np.concatenate([b.decode() for b in log.iter_camera(batch_size=4)])


def run(build, frames, batch):
    scorer = build()
    scorer.reset()
    parts = {o: [] for o in scorer.outputs}
    for start in range(0, len(frames), batch):
        out = scorer.score(frames[start : start + batch])
        assert set(out) == set(scorer.outputs)
        for o in scorer.outputs:
            parts[o].append(out[o])
    return {o: FrameScores.concat(p) for o, p in parts.items()}


def check_shared_behaviour(build, frames):
    """What every scorer must do: score each frame, finite and >= 0, deterministically, and the
    same whatever the batch size."""
    assert isinstance(build(), Scorer)
    first = run(build, frames, batch=4)
    again = run(build, frames, batch=4)
    other_batching = run(build, frames, batch=3)
    for output, result in first.items():
        assert len(result) == len(frames) == 10
        assert np.all(np.isfinite(result.score)) and np.all(result.score >= 0)
        np.testing.assert_array_equal(result.score, again[output].score)
        # seeded per frame: the batch size does not change a frame's score
        np.testing.assert_allclose(result.score, other_batching[output].score, rtol=1e-5, atol=1e-9)
        for values in result.fields().values():
            assert values.shape == (10,) and np.all(np.isfinite(values))


def check_module_shape(name):
    """The registry's contract of a scorer module (see workbench.scoring.registry)."""
    entry = REGISTRY[name]
    assert dataclasses.is_dataclass(entry.config_cls)
    assert entry.config_cls.__dataclass_params__.frozen
    for method in ("from_files", "model_paths", "with_random_weights"):
        assert callable(getattr(entry.scorer_cls, method, None)), f"{name}: SCORER.{method}"
    assert entry.scorer_cls.outputs
    cases = entry.bench_cases
    assert any(c.quick for c in cases) and any(c.full for c in cases), f"{name}: BENCH_CASES"
    assert isinstance(random_weight_scorer(name), BenchableScorer)


@pytest.mark.parametrize("name", scorer_names())
def test_every_scorer_scores_every_frame_finite_non_negative_and_deterministic(name, tiny_log):
    check_module_shape(name)
    check_shared_behaviour(lambda: random_weight_scorer(name), frames_of(tiny_log))


@pytest.mark.parametrize("name", CHECKPOINT_SCORERS)
def test_every_builtin_scorer_does_the_same_from_its_checkpoints(name, specs, tiny_log):
    check_shared_behaviour(specs[name].build, frames_of(tiny_log))


@pytest.mark.parametrize("name", ["mc_dropout", "deep_ensemble"])
def test_stochastic_scorers_report_sample_statistics(name, specs, tiny_log):
    result = run(specs[name].build, frames_of(tiny_log), batch=5)[""]
    np.testing.assert_array_equal(result.score, result.variance)
    np.testing.assert_allclose(result.std, np.sqrt(result.variance))
    assert result.n_samples == (4 if name == "mc_dropout" else 3)
    assert np.all(result.score > 0)


def test_a_different_seed_gives_different_mc_dropout_scores(models, tiny_log):
    from workbench.scoring import parse_scorer_spec

    frames = frames_of(tiny_log)
    a = run(
        parse_scorer_spec(f"mc_dropout:model={models['mcd']},samples=4,seed=1").build, frames, 10
    )[""].score
    b = run(
        parse_scorer_spec(f"mc_dropout:model={models['mcd']},samples=4,seed=2").build, frames, 10
    )[""].score
    assert not np.allclose(a, b)
