"""DAVE-2 shapes, parameter count, MC-Dropout behaviour, and the preprocessing on known images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from workbench.errors import ConfigError
from workbench.models.dave2 import Dave2, Dave2Config
from workbench.models.preprocessing import (
    INPUT_HEIGHT,
    INPUT_WIDTH,
    crop_resize,
    preprocess_batch,
    preprocess_frame,
    to_network_input,
)


def test_shapes_and_parameter_count():
    model = Dave2()
    assert sum(p.numel() for p in model.parameters()) == 386_619  # "about 387k"
    x = torch.zeros(4, 3, INPUT_HEIGHT, INPUT_WIDTH)
    assert model(x).shape == (4, 1)
    assert model.hidden(x).shape == (4, 10)
    # hidden(x, start) resumes after the first layers: conv1 then the rest = the whole trunk
    after_conv1 = model.act(model.conv1(x))
    torch.testing.assert_close(model.hidden(after_conv1, start=1), model.hidden(x))


def test_config_is_validated():
    with pytest.raises(ConfigError, match="dropout_rate"):
        Dave2Config(dropout_rate=1.0)
    with pytest.raises(ConfigError, match="Available"):
        Dave2Config(activation="swish")


def test_mc_dropout_is_stochastic_in_train_mode_and_deterministic_in_eval():
    torch.manual_seed(0)
    model = Dave2(Dave2Config(dropout_rate=0.2))
    x = torch.randn(2, 3, INPUT_HEIGHT, INPUT_WIDTH)
    model.train()
    with torch.no_grad():
        a, b = model(x), model(x)
    assert not torch.equal(a, b)
    model.eval()
    with torch.no_grad():
        c, d = model(x), model(x)
    assert torch.equal(c, d)


def test_model_without_dropout_is_deterministic_even_in_train_mode():
    model = Dave2().train()
    x = torch.randn(2, 3, INPUT_HEIGHT, INPUT_WIDTH)
    with torch.no_grad():
        assert torch.equal(model(x), model(x))


def test_preprocessing_of_a_uniform_grey_frame():
    frame = np.full((160, 320, 3), 100, dtype=np.uint8)
    out = preprocess_frame(frame)
    assert out.shape == (80, 160, 3) and out.dtype == np.float32
    # grey: Y = 100, U = V = 128 -> scaled by x / 127.5 - 1
    np.testing.assert_allclose(out[..., 0], 100 / 127.5 - 1, atol=1e-6)
    np.testing.assert_allclose(out[..., 1:], 128 / 127.5 - 1, atol=1e-6)


def test_preprocessing_crops_sky_and_hood_and_keeps_left_right():
    frame = np.zeros((160, 320, 3), dtype=np.uint8)
    frame[:60] = 255  # sky: cropped away
    frame[135:] = (0, 255, 0)  # hood: cropped away
    frame[60:135, :160] = (255, 0, 0)  # road, left half red
    frame[60:135, 160:] = (0, 0, 255)  # road, right half blue
    small = crop_resize(frame)
    assert small.shape == (80, 160, 3)
    assert (small[:, :80] == (255, 0, 0)).all() and (small[:, 80:] == (0, 0, 255)).all()
    yuv_red = cv2.cvtColor(np.full((1, 1, 3), (255, 0, 0), np.uint8), cv2.COLOR_RGB2YUV)[0, 0]
    # Y of pure red = 0.299 * 255 = 76
    assert yuv_red[0] == 76
    out = to_network_input(small)
    np.testing.assert_allclose(
        out[:, :80], np.broadcast_to(yuv_red.astype(np.float32) / 127.5 - 1, (80, 80, 3)), atol=1e-6
    )
    assert out.min() >= -1.0 and out.max() <= 1.0


def test_preprocess_batch_is_nchw_and_matches_the_frame_function():
    frames = np.random.default_rng(0).integers(0, 256, (3, 160, 320, 3), dtype=np.uint8)
    batch = preprocess_batch(frames)
    assert batch.shape == (3, 3, 80, 160) and batch.dtype == torch.float32
    np.testing.assert_array_equal(batch[1].permute(1, 2, 0).numpy(), preprocess_frame(frames[1]))


def test_the_documented_upstream_overflow_negates_the_image():
    # what the module docstring says about `img.astype('uint8') * 255` upstream
    img = np.arange(256, dtype=np.uint8).reshape(16, 16, 1).repeat(3, axis=2)
    upstream = img.astype("uint8") * np.uint8(255)
    expected = ((256 - img.astype(np.int32)) % 256).astype(np.uint8)
    np.testing.assert_array_equal(upstream, expected)


def test_bad_frames_are_rejected():
    with pytest.raises(ValueError, match="uint8"):
        preprocess_frame(np.zeros((160, 320, 3), np.float32))
    with pytest.raises(ValueError, match="batch"):
        preprocess_batch(np.zeros((160, 320, 3), np.uint8))
