"""ThirdEye and SelfOracle as upstream computes them, checked against small computations by hand.

Upstream: the ICST 2024 replication package (``scripts/heatmap.py``: tf-keras-vis 0.8.0
``Saliency(model)(score, x, smooth_samples=20, smooth_noise=0.2)``; ``selforacle/vae.py``: the
``track1-MSE-latent2`` VAE, trained without the KL term).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn
from typer.testing import CliRunner

from tests.factories import make_simulation, write_log
from tests.scoring.scoring_factories import dave2
from workbench.cli.main import app
from workbench.errors import ConfigError
from workbench.models.selforacle import (
    INPUT_HEIGHT,
    INPUT_WIDTH,
    SelfOracleConfig,
    SelfOracleTraining,
    SelfOracleVAE,
    vae_loss,
)
from workbench.scoring import parse_scorer_spec
from workbench.scoring.thirdeye import (
    ThirdEyeConfig,
    ThirdEyeScorer,
    saliency_inputs,
    smoothgrad_maps,
    smoothgrad_noise,
)


def camera_frames(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 160, 320, 3), dtype=np.uint8)


# -- SmoothGrad by hand -------------------------------------------------------------------------


def _two_layer_smoothgrad_by_hand(w1, b1, w2, x, noise, level, pixel_scale, abs_first=True):
    """numpy, float64: y = w2 . relu(w1 z + b1) with z the NCHW-flattened noisy image, so that
    dy/dz = w1^T (w2 * [w1 z + b1 > 0])."""
    batch, samples, height, width, channels = noise.shape
    maps = []
    for b in range(batch):
        spread = level * (x[b].max() - x[b].min())
        grads = []
        for s in range(samples):
            z = (x[b] + noise[b, s] * spread).transpose(2, 0, 1).ravel()
            grad = w1.T @ (w2 * (w1 @ z + b1 > 0)) / pixel_scale
            grads.append(grad.reshape(channels, height, width))
        grads = np.stack(grads)
        mean = np.abs(grads).mean(axis=0) if abs_first else np.abs(grads.mean(axis=0))
        saliency = mean.max(axis=0)  # over colour channels
        low, high = saliency.min(), saliency.max()
        maps.append((saliency - low) / (high - low + 1e-7))
    return np.stack(maps)


def test_smoothgrad_takes_the_absolute_value_of_each_noisy_gradient_then_averages():
    torch.manual_seed(1)
    height, width, channels, hidden, samples = 3, 4, 3, 5, 6
    model = nn.Sequential(
        nn.Flatten(), nn.Linear(channels * height * width, hidden), nn.ReLU(), nn.Linear(hidden, 1)
    )
    x = torch.rand(2, height, width, channels) * 2 - 1  # NHWC, in the network's [-1, 1]
    noise = torch.randn(2, samples, height, width, channels)
    w1, b1 = (p.detach().double().numpy() for p in (model[1].weight, model[1].bias))
    w2 = model[3].weight.detach().double().numpy()[0]
    args = (w1, b1, w2, x.double().numpy(), noise.double().numpy(), 0.2, 127.5)
    expected = _two_layer_smoothgrad_by_hand(*args)
    maps = smoothgrad_maps(model, x, noise.clone(), 0.2)
    np.testing.assert_allclose(maps, expected, atol=1e-6)
    # the test tells the two orders apart: averaging first (the old implementation) differs
    assert np.abs(_two_layer_smoothgrad_by_hand(*args, abs_first=False) - expected).max() > 0.05


def test_smoothgrad_noise_level_is_a_fraction_of_each_input_range():
    # a model whose input gradient is the input itself (y = sum(z^2) / 2): the map is |x + noise|
    class HalfSquare(nn.Module):
        def forward(self, z):
            return (z**2).sum(dim=(1, 2, 3), keepdim=True)[:, :, 0, 0] / 2

    x = torch.tensor([[[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]]])  # (1, 1, 2, 3): range 1
    noise = torch.tensor([[[[[1.0, 0.0, 0.0], [0.0, 0.0, -2.0]]]]])  # one sample
    maps = smoothgrad_maps(HalfSquare(), x, noise.clone(), 0.5, pixel_scale=1.0)
    # noisy = x + 0.5 x noise = [[0.5, 0, 0], [1, 1, 0]] -> max over channels [0.5, 1]
    assert maps.shape == (1, 1, 2)
    np.testing.assert_allclose(maps, [[[0.0, 0.5 / (0.5 + 1e-7)]]], rtol=1e-6)


# -- the ThirdEye scorer --------------------------------------------------------------------------


def _per_sample_loop(model, frames, config, first_frame=0):
    """One noisy copy at a time through the plain (NCHW) network: the reference for batching."""
    x = saliency_inputs(frames, config.input)
    maps = []
    for i in range(len(frames)):
        noise = smoothgrad_noise(
            torch.empty((config.smooth_samples, *x.shape[1:])), config.seed, first_frame + i
        )
        spread = config.smooth_noise * (x[i].max() - x[i].min())
        total = torch.zeros(x.shape[3], *x.shape[1:3])
        for s in range(config.smooth_samples):
            z = (x[i] + noise[s] * spread).permute(2, 0, 1)[None].contiguous().requires_grad_(True)
            (grad,) = torch.autograd.grad(model(z).sum(), z)
            total += (grad[0] / 127.5).abs()
        saliency = (total / config.smooth_samples).amax(dim=0)
        maps.append((saliency - saliency.min()) / (saliency.max() - saliency.min() + 1e-7))
    return torch.stack(maps).numpy()


@pytest.mark.parametrize("source", ["upstream", "model"])
@pytest.mark.parametrize("max_rows", [0, 3, 8])
def test_batched_thirdeye_equals_the_per_sample_loop(source, max_rows):
    model = dave2(0)
    config = ThirdEyeConfig(input=source, smooth_samples=4, seed=3, max_rows=max_rows)
    frames = camera_frames(3)
    maps = ThirdEyeScorer(config, model).attention_maps(frames)
    np.testing.assert_allclose(maps, _per_sample_loop(model, frames, config), atol=1e-6)


def test_thirdeye_noise_depends_on_seed_and_frame_not_on_batching():
    model, frames = dave2(0), camera_frames(5)
    config = ThirdEyeConfig(smooth_samples=3, max_rows=6)
    whole = ThirdEyeScorer(config, model).score(frames)
    split = ThirdEyeScorer(config, model)
    parts = [split.score(frames[:2]), split.score(frames[2:])]
    for output in ("avg", "avg_grad"):
        joined = np.concatenate([p[output].score for p in parts])
        np.testing.assert_allclose(joined, whole[output].score, rtol=1e-6)
    other_seed = ThirdEyeScorer(ThirdEyeConfig(smooth_samples=3, seed=1), model).score(frames)
    assert not np.allclose(other_seed["avg"].score, whole["avg"].score)


def test_upstream_input_is_the_whole_frame_and_model_input_the_crop():
    frames = camera_frames(1)
    sky_changed = frames.copy()
    sky_changed[0, :40] = 255 - sky_changed[0, :40]  # the top quarter: cropped away by DAVE-2
    for source, sees_the_sky in (("upstream", True), ("model", False)):
        a = saliency_inputs(frames, source)
        b = saliency_inputs(sky_changed, source)
        assert a.shape == (1, 80, 160, 3) and a.min() >= -1 and a.max() <= 1
        assert bool((a != b).any()) is sees_the_sky
    # upstream feeds RGB: a pure red frame has its red channel at the top of the range
    red = np.zeros((1, 160, 320, 3), dtype=np.uint8)
    red[..., 0] = 255
    np.testing.assert_array_equal(saliency_inputs(red, "upstream")[0, 0, 0], [1.0, -1.0, -1.0])


def test_thirdeye_input_option_defaults_to_upstream_and_is_checked():
    assert ThirdEyeConfig().input == "upstream"
    assert parse_scorer_spec("thirdeye:input=model").config.input == "model"
    with pytest.raises(ConfigError, match="input must be one of upstream, model"):
        parse_scorer_spec("thirdeye:input=yuv")


# -- SelfOracle -----------------------------------------------------------------------------------


def _vae(seed: int = 0) -> SelfOracleVAE:
    torch.manual_seed(seed)
    return SelfOracleVAE(SelfOracleConfig(hidden=8))


def test_selforacle_trains_without_the_kl_term_by_default():
    assert SelfOracleTraining().kl_weight == 0.0
    with pytest.raises(ConfigError, match="kl_weight must be >= 0"):
        SelfOracleTraining(kl_weight=-1.0)


@pytest.mark.parametrize("kl_weight", [0.0, 1.0, 0.25])
def test_vae_loss_is_upstream_mse_plus_weighted_kl(kl_weight):
    model = _vae()
    x = torch.rand(4, INPUT_HEIGHT * INPUT_WIDTH * 3)
    loss = vae_loss(model, x, kl_weight, torch.Generator().manual_seed(5))
    # by hand, with the same latent noise: upstream's train_step
    with torch.no_grad():
        mean, log_var = (t.double().numpy() for t in model.encode(x))
        eps = torch.randn(mean.shape, generator=torch.Generator().manual_seed(5)).double().numpy()
        z = torch.from_numpy(mean + np.exp(0.5 * log_var) * eps).float()
        reconstruction = model.decode(z).double().numpy()
    mse = np.mean((reconstruction - x.double().numpy()) ** 2, axis=1)  # keras mean_squared_error
    expected = np.mean(mse) * INPUT_HEIGHT * INPUT_WIDTH
    expected += kl_weight * -0.5 * np.mean(1 + log_var - mean**2 - np.exp(log_var))
    np.testing.assert_allclose(float(loss.detach()), expected, rtol=1e-5)


def test_train_selforacle_kl_weight_option_reaches_the_model_card(tmp_path):
    from workbench.models.checkpoints import load_checkpoint

    nominal = write_log(
        tmp_path / "nominal.mcap",
        make_simulation(n_frames=4, image_shape=(40, 80), role="nominal", name="nom"),
    )
    cards = {}
    for weight in (None, "0.5"):
        out = tmp_path / f"so-{weight}.safetensors"
        extra = [] if weight is None else ["--kl-weight", weight]
        args = ["train", "selforacle", str(nominal), "--out", str(out), "--epochs", "1", "-q"]
        result = CliRunner().invoke(app, [*args, *extra])
        assert result.exit_code == 0, result.output
        cards[weight] = load_checkpoint(out, expect="selforacle")[1]["training"]
    assert cards[None]["kl_weight"] == 0.0 and cards["0.5"]["kl_weight"] == 0.5


@pytest.mark.parametrize(("kernel", "height", "width"), [(5, 80, 160), (3, 10, 12), (4, 8, 6)])
def test_stride_two_conv_input_gradient_equals_autograd(kernel, height, width):
    from workbench.scoring.thirdeye import StrideTwoConv

    torch.manual_seed(kernel)
    conv = nn.Conv2d(3, 7, kernel, stride=2).requires_grad_(False)
    x = torch.randn(2, 3, height, width)
    upstream = torch.randn_like(conv(x))
    grads = []
    for layer in (conv, StrideTwoConv(conv)):
        leaf = x.clone().requires_grad_(True)
        with torch.enable_grad():
            out = layer(leaf)
            (grad,) = torch.autograd.grad((out * upstream).sum(), leaf)
        np.testing.assert_allclose(out.detach().numpy(), conv(x).numpy(), atol=1e-6)
        grads.append(grad.numpy())
    np.testing.assert_allclose(grads[1], grads[0], atol=1e-5)
