"""Method-level tests with answers that can be checked by hand."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.scoring.scoring_factories import dave2
from workbench.errors import ConfigError, ModelError, UnknownScorerError
from workbench.models.preprocessing import preprocess_batch
from workbench.scoring import (
    get_scorer,
    make_spec,
    parse_scorer_spec,
    sample_statistics,
    scorer_names,
)
from workbench.scoring.deep_ensemble import DeepEnsembleConfig, DeepEnsembleScorer, loop_predictions
from workbench.scoring.mc_dropout import MCDropoutConfig, MCDropoutScorer
from workbench.scoring.thirdeye import ThirdEyeConfig, ThirdEyeScorer


def frames(n=5, seed=0, shape=(40, 80)):
    return np.random.default_rng(seed).integers(0, 256, (n, *shape, 3), dtype=np.uint8)


# -- the shared reduction ---------------------------------------------------------------------


def test_sample_statistics_by_hand():
    result = sample_statistics(np.array([[0.0, 1.0], [2.0, 2.0], [1.0, 3.0]]))
    np.testing.assert_allclose(result.mean, [0.5, 2.0, 2.0])
    np.testing.assert_allclose(result.variance, [0.25, 0.0, 1.0])  # population variance
    np.testing.assert_allclose(result.std, [0.5, 0.0, 1.0])
    assert result.n_samples == 2
    np.testing.assert_allclose(sample_statistics(np.array([[0.0, 1.0]]), ddof=1).variance, [0.5])
    with pytest.raises(ConfigError, match="ddof=1"):
        sample_statistics(np.array([[1.0]]), ddof=1)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=2, max_size=9), st.sampled_from([0, 1]))
def test_sample_statistics_matches_numpy(values, ddof):
    result = sample_statistics(np.array([values]), ddof=ddof)
    assert result.score[0] >= 0
    np.testing.assert_allclose(result.variance, [np.var(values, ddof=ddof)], atol=1e-12)


# -- deep ensembles ---------------------------------------------------------------------------


def test_fused_ensemble_equals_the_loop_over_members():
    members = [dave2(seed) for seed in range(4)]
    x = preprocess_batch(frames(6))
    config = DeepEnsembleConfig(max_rows=8, fused_max_frames=0)  # 2 frames per chunk, all fused
    scorer = DeepEnsembleScorer(config, members)
    fused = scorer.predictions(frames(6))
    loop = loop_predictions(members, x).double().numpy()
    assert fused.shape == (6, 4)
    np.testing.assert_allclose(fused, loop, atol=1e-6, rtol=0)
    looped = DeepEnsembleScorer(DeepEnsembleConfig(fused=False), members).predictions(frames(6))
    np.testing.assert_allclose(fused, looped, atol=1e-6, rtol=0)


def test_fused_ensemble_equals_the_loop_with_another_activation():
    from workbench.models.dave2 import Dave2, Dave2Config

    torch.manual_seed(0)
    members = [Dave2(Dave2Config(activation="elu")) for _ in range(3)]
    config = DeepEnsembleConfig(fused_max_frames=0)
    fused = DeepEnsembleScorer(config, members).predictions(frames(3))
    np.testing.assert_allclose(
        fused, loop_predictions(members, preprocess_batch(frames(3))).numpy(), atol=1e-6
    )


@pytest.mark.parametrize(
    ("max_rows", "max_frames", "fused_calls"),
    # 3 members: max_rows 3 gives chunks of 1 frame (5 of them), 12 gives chunks of 4 and 1
    [(3, 1, [1] * 5), (12, 1, [1]), (12, 3, [1]), (12, 4, [4, 1]), (12, 0, [4, 1])],
)
def test_chunks_up_to_fused_max_frames_run_fused_and_larger_ones_the_loop(
    max_rows, max_frames, fused_calls
):
    members = [dave2(seed) for seed in range(3)]
    config = DeepEnsembleConfig(max_rows=max_rows, fused_max_frames=max_frames)
    scorer = DeepEnsembleScorer(config, members)
    network, calls = scorer.fused, []
    scorer.fused = lambda x: calls.append(len(x)) or network(x)
    predicted = scorer.predictions(frames(5))
    assert calls == fused_calls
    np.testing.assert_allclose(
        predicted, loop_predictions(members, preprocess_batch(frames(5))).numpy(), atol=1e-6
    )


def test_fused_max_frames_below_zero_is_refused():
    with pytest.raises(ConfigError, match="fused_max_frames"):
        DeepEnsembleConfig(fused_max_frames=-1)


def test_the_onnxruntime_engine_scores_as_the_torch_engine(models):
    # through the real scorer: checkpoints on disk, chunks of 2, 2 and 1 frames (3 members)
    torch_spec = parse_scorer_spec(f"deep_ensemble:model={models['ensemble']},max_rows=6")
    onnx_spec = parse_scorer_spec(
        f"deep_ensemble:model={models['ensemble']},max_rows=6,engine=onnxruntime"
    )
    scorer = onnx_spec.build()
    assert scorer.onnx is not None and scorer.fused is None
    [expected] = torch_spec.build().score(frames(5)).values()
    [found] = scorer.score(frames(5)).values()
    assert found.n_samples == expected.n_samples == 3
    np.testing.assert_allclose(found.score, expected.score, rtol=1e-5, atol=0)
    np.testing.assert_allclose(found.mean, expected.mean, rtol=1e-5, atol=1e-9)
    # a single frame, and another activation
    from workbench.models.dave2 import Dave2, Dave2Config

    torch.manual_seed(1)
    members = [Dave2(Dave2Config(activation="elu")) for _ in range(2)]
    onnx = DeepEnsembleScorer(DeepEnsembleConfig(engine="onnxruntime"), members)
    reference = loop_predictions(members, preprocess_batch(frames(1))).double().numpy()
    np.testing.assert_allclose(onnx.predictions(frames(1)), reference, rtol=1e-5, atol=1e-9)


def test_the_onnxruntime_session_follows_torchs_thread_count():
    scorer = DeepEnsembleScorer(
        DeepEnsembleConfig(engine="onnxruntime"), [dave2(seed) for seed in range(2)]
    )
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        first = scorer.onnx._ready()
        assert scorer.onnx._ready() is first
        torch.set_num_threads(2)
        assert scorer.onnx._ready() is not first and scorer.onnx._threads == 2
    finally:
        torch.set_num_threads(threads)


def test_the_engine_is_recorded_only_when_it_is_not_the_default(models):
    folder = models["ensemble"]
    default = parse_scorer_spec(f"deep_ensemble:model={folder}").config_dict()
    # the record of every derived log written before the option existed
    assert set(default) == {"model", "members", "ddof", "fused", "fused_max_frames", "max_rows"}
    assert parse_scorer_spec(f"deep_ensemble:model={folder},engine=torch").config_dict() == default
    onnx = parse_scorer_spec(f"deep_ensemble:model={folder},engine=onnxruntime").config_dict()
    assert onnx == {**default, "engine": "onnxruntime"}
    with pytest.raises(ConfigError, match="engine must be one of torch, onnxruntime"):
        parse_scorer_spec(f"deep_ensemble:model={folder},engine=tensorrt")


def test_identical_members_give_zero_variance():
    member = dave2(1)
    clones = [dave2(1) for _ in range(3)]
    assert all(torch.equal(member.conv1.weight, c.conv1.weight) for c in clones)
    result = DeepEnsembleScorer(DeepEnsembleConfig(), clones).score(frames(4))[""]
    np.testing.assert_allclose(result.score, 0.0, atol=1e-14)
    assert result.n_samples == 3


def test_ddof_one_scales_the_ensemble_variance_by_n_over_n_minus_one():
    members = [dave2(seed) for seed in range(3)]
    zero = DeepEnsembleScorer(DeepEnsembleConfig(ddof=0), members).score(frames(3))[""].score
    one = DeepEnsembleScorer(DeepEnsembleConfig(ddof=1), members).score(frames(3))[""].score
    np.testing.assert_allclose(one, zero * 3 / 2)


def test_an_ensemble_needs_two_dave2_members():
    with pytest.raises(ModelError, match="at least 2"):
        DeepEnsembleScorer(DeepEnsembleConfig(), [dave2(0)])


# -- MC-Dropout -------------------------------------------------------------------------------


def test_mc_dropout_with_rate_zero_gives_zero_variance():
    scorer = MCDropoutScorer(MCDropoutConfig(samples=8, rate=0.0), dave2(0, dropout=0.2))
    result = scorer.score(frames(3))[""]
    np.testing.assert_allclose(result.score, 0.0, atol=1e-14)
    # and the mean is the deterministic network's prediction
    model = dave2(0)
    with torch.inference_mode():
        expected = model(preprocess_batch(frames(3)))[:, 0].double().numpy()
    np.testing.assert_allclose(result.mean, expected, atol=1e-6)


def test_mc_dropout_shares_conv1_and_draws_fresh_masks_per_sample():
    scorer = MCDropoutScorer(MCDropoutConfig(samples=16), dave2(0, dropout=0.3))
    predictions = scorer.predictions(frames(2))
    assert predictions.shape == (2, 16)
    assert len(np.unique(predictions[0])) == 16  # no two samples share their masks


def masks_of(dropout, frames, per_frame, layers=1):
    """The keep masks ``(layers, frames, per_frame)`` the dropout draws for frames 0..frames."""
    dropout.start(seed=0, first_frame=0, frames=frames)
    return np.stack([dropout.keep(per_frame) for _ in range(layers)])


def test_mc_dropout_masks_drop_the_configured_fraction_exactly_to_16_bits():
    from workbench.scoring.mc_dropout import PerFrameDropout

    for rate in (0.05, 0.25, 0.5):
        dropout = PerFrameDropout(rate)
        assert abs(dropout.rate - rate) <= 2**-17 and dropout.scale == 1 / (1 - dropout.rate)
        keep = masks_of(dropout, frames=2, per_frame=400_000)
        for row in keep[0]:  # each frame's stream drops its own share: 4 sigma of a binomial
            assert abs((1 - row.mean()) - dropout.rate) < 4 * np.sqrt(rate * (1 - rate) / 4e5)
    dropout = PerFrameDropout(0.25)
    dropout.start(seed=0, first_frame=0, frames=2)
    out = dropout(torch.ones(2, 100_000))
    assert set(out.unique().tolist()) == {0.0, 1.0}  # the 1 / (1 - rate) scale lives in the weights
    with pytest.raises(ConfigError, match="16-bit"):
        PerFrameDropout(1e-6)


def test_mc_dropout_masks_are_independent_across_samples_frames_and_layers():
    from workbench.scoring.mc_dropout import PerFrameDropout

    rate, samples, features = 0.3, 8, 20_000
    keep = masks_of(PerFrameDropout(rate), frames=3, per_frame=samples * features, layers=2)
    drop = ~keep.reshape(2, 3, samples, features)
    tolerance = 4 * np.sqrt(rate**2 * (1 - rate**2) / features)  # 4 sigma of a joint rate
    pairs = [
        (drop[0, 0, 0], drop[0, 0, 1]),  # two samples of one frame
        (drop[0, 0, 0], drop[0, 1, 0]),  # the same sample of two frames
        (drop[0, 2, 5], drop[1, 2, 5]),  # one sample in two layers
    ]
    for a, b in pairs:  # dropped together as often as independent draws would be
        assert abs((a & b).mean() - rate**2) < tolerance
    assert not (drop[0, 0, 0] == drop[0, 0, 1]).all()


def test_mc_dropout_masks_depend_only_on_seed_frame_and_layer():
    from workbench.scoring.mc_dropout import PerFrameDropout

    dropout = PerFrameDropout(0.2)
    together = masks_of(dropout, frames=4, per_frame=1000, layers=3)
    dropout.start(seed=0, first_frame=2, frames=1)  # frame 2 on its own
    alone = np.stack([dropout.keep(1000) for _ in range(3)])
    np.testing.assert_array_equal(alone[:, 0], together[:, 2])
    dropout.start(seed=1, first_frame=2, frames=1)
    assert not np.array_equal(dropout.keep(1000), together[0, 2])


def test_mc_dropout_scores_do_not_depend_on_the_batch_size():
    batch = frames(7, shape=(160, 320))
    model = dave2(0, dropout=0.2)
    config = MCDropoutConfig(samples=6, max_rows=12)  # two frames per chunk
    whole = MCDropoutScorer(config, model).predictions(batch)
    for size in (1, 3):
        scorer = MCDropoutScorer(config, dave2(0, dropout=0.2))
        parts = [scorer.predictions(batch[i : i + size]) for i in range(0, len(batch), size)]
        # the same masks; the convolutions may sum in another order at another batch size
        np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-6)
    wide = MCDropoutScorer(replace(config, max_rows=48), dave2(0, dropout=0.2)).predictions(batch)
    np.testing.assert_allclose(wide, whole, rtol=0, atol=1e-6)
    assert np.ptp(whole, axis=1).min() > 1e-4  # while another mask moves a prediction by more


def test_mc_dropout_equals_inverted_dropout_computed_by_hand():
    from workbench.models.dave2 import CONV_LAYERS, DENSE_LAYERS
    from workbench.scoring.seeding import frame_bit_generator

    rate, samples = 0.3, 4
    scorer = MCDropoutScorer(MCDropoutConfig(samples=samples, seed=5), dave2(0, dropout=rate))
    batch = frames(2)
    predictions = scorer.predictions(batch)
    reference = dave2(0, dropout=rate)
    threshold = round(rate * 65536)
    for frame in range(2):

        def drop(h, layer, frame=frame):
            # 16-bit draws of stream (seed, frame, layer), in memory order: (S, H, W, C) for
            # the channels_last convolutions, (S, features) for the dense layers
            draws = frame_bit_generator(5, frame, layer).random_raw(-(-h.numel() // 4))
            keep = torch.from_numpy(draws.view(np.uint16)[: h.numel()] >= threshold)
            if h.dim() == 4:
                n, c, height, width = h.shape
                keep = keep.view(n, height, width, c).permute(0, 3, 1, 2)
            return h * keep.view(h.shape) / (1 - threshold / 65536)

        with torch.inference_mode():
            first = torch.relu(reference.conv1(preprocess_batch(batch[frame : frame + 1])))
            h = drop(first.repeat_interleave(samples, 0), 0)
            for layer, name in enumerate(CONV_LAYERS[1:] + DENSE_LAYERS[:-1], start=1):
                if name == "fc1":
                    h = torch.flatten(h, 1)
                h = drop(torch.relu(getattr(reference, name)(h)), layer)
            expected = reference.fc4(h)[:, 0].double().numpy()
        np.testing.assert_allclose(predictions[frame], expected, rtol=1e-5, atol=1e-6)


def test_mc_dropout_refuses_a_model_without_dropout():
    with pytest.raises(ModelError, match="without dropout"):
        MCDropoutScorer(MCDropoutConfig(), dave2(0))


# -- ThirdEye ---------------------------------------------------------------------------------


def test_thirdeye_maps_are_normalised_and_avg_grad_starts_at_zero():
    scorer = ThirdEyeScorer(ThirdEyeConfig(smooth_samples=2, maps=True), dave2(0))
    batch = frames(4)
    out = scorer.score(batch)
    maps = out["avg"].maps
    assert maps.shape == (4, 80, 160)
    # min-max normalised (up to tf-keras-vis' epsilon of 1e-7, not small beside untrained gradients)
    assert maps.min() >= 0 and maps.max() <= 1 and (maps.max(axis=(1, 2)) > 0.9).all()
    assert (maps.min(axis=(1, 2)) == 0).all()
    np.testing.assert_allclose(out["avg"].score, maps.mean(axis=(1, 2)), rtol=1e-6)
    grad = out["avg_grad"].score
    assert grad[0] == 0.0
    np.testing.assert_allclose(grad[1], np.abs(maps[1] - maps[0]).mean(), rtol=1e-5)
    # the previous map is carried into the next batch, and forgotten by reset()
    assert scorer.score(batch[:1])["avg_grad"].score[0] > 0
    scorer.reset()
    assert scorer.score(batch[:1])["avg_grad"].score[0] == 0.0


def test_thirdeye_without_noise_is_the_plain_gradient():
    model = dave2(0)
    config = ThirdEyeConfig(input="model", smooth_samples=1, smooth_noise=0.0)
    maps = ThirdEyeScorer(config, model).attention_maps(frames(1))
    x = preprocess_batch(frames(1)).requires_grad_(True)
    (grad,) = torch.autograd.grad(model(x).sum(), x)
    saliency = (grad / 127.5).abs().amax(dim=1)[0]  # in pixel units, as upstream's gradients
    expected = (saliency - saliency.min()) / (saliency.max() - saliency.min() + 1e-7)
    np.testing.assert_allclose(maps[0], expected.numpy(), atol=1e-6)


# -- SelfOracle -------------------------------------------------------------------------------


def test_selforacle_training_lowers_the_loss_and_scores_novel_frames_higher():
    from workbench.models.selforacle import (
        SelfOracleConfig,
        SelfOracleTraining,
        preprocess_selforacle,
        train_selforacle,
    )
    from workbench.scoring.selforacle import SelfOracleScorer, SelfOracleScorerConfig

    nominal = (
        np.zeros((16, 40, 80, 3), dtype=np.uint8)
        + np.arange(80, dtype=np.uint8)[None, None, :, None]
    )
    model, losses = train_selforacle(
        preprocess_selforacle(nominal),
        SelfOracleTraining(epochs=15, batch_size=8, learning_rate=3e-3),
        SelfOracleConfig(hidden=16),
    )
    assert losses[-1] < losses[0]
    scorer = SelfOracleScorer(SelfOracleScorerConfig(), model)
    seen = scorer.score(nominal[:2])[""].score
    novel = scorer.score(frames(2))[""].score
    assert novel.min() > seen.max()


def test_selforacle_vae_has_the_published_size():
    from workbench.models.selforacle import SelfOracleVAE

    assert 39_000_000 < sum(p.numel() for p in SelfOracleVAE().parameters()) < 39_700_000


# -- registry and specs -----------------------------------------------------------------------


def test_unknown_scorer_lists_the_known_ones():
    with pytest.raises(UnknownScorerError) as error:
        get_scorer("mc_droput")
    assert "mc_droput" in str(error.value)
    for name in scorer_names():
        assert name in str(error.value)


def test_spec_options_labels_and_errors(models):
    spec = parse_scorer_spec(f"mc_dropout:model={models['mcd']},samples=64,rate=0.1")
    assert spec.label == "mcd_s64" and spec.config.samples == 64 and spec.config.rate == 0.1
    assert parse_scorer_spec(f"deep_ensemble:model={models['ensemble']}").label == "de3"
    assert parse_scorer_spec(f"deep_ensemble:model={models['ensemble']},members=2").label == "de2"
    assert parse_scorer_spec(f"thirdeye:model={models['member']}").output_labels() == {
        "avg": "thirdeye_avg",
        "avg_grad": "thirdeye_avg_grad",
    }
    assert parse_scorer_spec(f"selforacle:model={models['selforacle']},label=so").label == "so"
    with pytest.raises(ConfigError, match="unknown option 'sample'.*samples"):
        parse_scorer_spec("mc_dropout:sample=3")
    with pytest.raises(ConfigError, match="samples=.many."):
        parse_scorer_spec("mc_dropout:samples=many")
    with pytest.raises(ConfigError, match="samples must be >= 2"):
        parse_scorer_spec("mc_dropout:samples=1")
    with pytest.raises(ConfigError, match="label"):
        parse_scorer_spec(f"selforacle:model={models['selforacle']},label=a/b")


def test_missing_default_models_name_the_command_that_makes_them(tmp_path):
    with pytest.raises(ModelError, match="dave2-de5.*workbench train"):
        make_spec("deep_ensemble", DeepEnsembleConfig(), root=tmp_path)
    spec = make_spec("mc_dropout", MCDropoutConfig(), root=tmp_path)
    with pytest.raises(ModelError, match="dave2-mcd.*workbench train"):
        spec.build(tmp_path)
    spec = parse_scorer_spec("selforacle")
    with pytest.raises(ModelError, match="workbench train selforacle"):
        spec.build(tmp_path)


def test_a_checkpoint_of_the_wrong_architecture_is_refused(models, tmp_path):
    # a SelfOracle VAE where a DAVE-2 is expected, and a DAVE-2 state dict under a VAE card
    with pytest.raises(ModelError, match="expected a dave2 checkpoint"):
        parse_scorer_spec(f"thirdeye:model={models['selforacle']}").build()
    import shutil

    wrong = tmp_path / "wrong.safetensors"
    shutil.copy(models["member"], wrong)
    shutil.copy(models["selforacle"].with_suffix(".json"), wrong.with_suffix(".json"))
    with pytest.raises(ModelError, match="do not fit the selforacle architecture"):
        parse_scorer_spec(f"selforacle:model={wrong}").build()
