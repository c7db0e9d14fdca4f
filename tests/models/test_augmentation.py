"""Augmentation: steering follows flips and shifts; 60 % of samples are touched."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError
from workbench.models.augmentation import (
    AugmentConfig,
    augment_batch,
    random_brightness,
    random_flip,
    random_shadow,
    random_translate,
)


class _Fixed:
    """A stand-in generator returning given values from ``random()``."""

    def __init__(self, *values: float) -> None:
        self.values = list(values)

    def random(self) -> float:
        return self.values.pop(0)


def _image() -> np.ndarray:
    image = np.zeros((80, 160, 3), np.uint8)
    image[:, :10] = 200
    return image


def test_flip_mirrors_and_negates_steering():
    flipped, steering = random_flip(_image(), 0.3, _Fixed(0.1))
    assert steering == -0.3
    assert (flipped[:, -10:] == 200).all() and (flipped[:, :10] == 0).all()
    same, steering = random_flip(_image(), 0.3, _Fixed(0.9))
    assert steering == 0.3 and np.array_equal(same, _image())


def test_translation_corrects_steering_per_pixel():
    # u = 1.0 -> tx = 50 * 0.5 = 25 px to the right; u = 0.5 -> ty = 0
    shifted, steering = random_translate(_image(), 0.1, _Fixed(1.0, 0.5), 50.0, 5.0, 0.004)
    assert steering == pytest.approx(0.1 + 25 * 0.004)
    assert (shifted[:, 25:35] == 200).all() and (shifted[:, :25] == 0).all()


def test_shadow_only_darkens_and_brightness_scales():
    image = np.full((80, 160, 3), 120, np.uint8)
    rng = np.random.default_rng(0)
    shadowed = random_shadow(image, rng)
    assert (shadowed <= image + 1).all() and (shadowed < image - 20).any()
    brighter = random_brightness(image, _Fixed(1.0), 0.4)  # ratio 1.2
    assert abs(int(brighter[0, 0, 0]) - 144) <= 1


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000))
def test_augment_batch_keeps_shapes_and_leaves_inputs_alone(seed):
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, (6, 80, 160, 3), dtype=np.uint8)
    steering = rng.uniform(-1, 1, 6).astype(np.float32)
    before = images.copy()
    out, labels = augment_batch(images, steering, rng, AugmentConfig())
    assert out.shape == images.shape and out.dtype == np.uint8 and labels.shape == (6,)
    assert np.array_equal(images, before)
    # flip + shift can move the label by at most |s| + 25 px * 0.004
    assert np.all(np.abs(labels) <= np.abs(steering) + 0.1 + 1e-6)


def test_augmentation_touches_about_sixty_percent():
    rng = np.random.default_rng(1)
    images = np.full((400, 80, 160, 3), 120, np.uint8)
    out, _ = augment_batch(images, np.zeros(400, np.float32), rng, AugmentConfig(flip=False))
    touched = np.array([not np.array_equal(o, i) for o, i in zip(out, images, strict=True)])
    assert 0.5 < touched.mean() < 0.7
    none, _ = augment_batch(
        images[:20], np.zeros(20, np.float32), rng, AugmentConfig(probability=0.0)
    )
    assert np.array_equal(none, images[:20])


def test_config_is_validated():
    with pytest.raises(ConfigError):
        AugmentConfig(probability=1.5)
