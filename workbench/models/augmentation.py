"""Training augmentation of DAVE-2, after the paper's replication package (Udacity recipe).

Applied to a sample with probability ``AugmentConfig.probability`` (0.6 upstream), each step on
the cropped 80x160 RGB image (between :func:`~workbench.models.preprocessing.crop_resize` and
:func:`~workbench.models.preprocessing.to_network_input`):

- horizontal flip with probability 1/2, steering negated;
- translation by up to +/- ``translate_x`` px sideways and ``translate_y`` px vertically, steering
  corrected by ``steering_per_px`` per px of sideways shift;
- a random shadow: the pixels on one side of a random line through the image darkened
  (HLS lightness times 0.5);
- brightness: HSV value times a factor in ``1 +/- brightness / 2``.

Upstream works on the 160x320 frame (translation range 100 px, 0.002 per px); here the image is
half that size, so the range is 50 px and the correction 0.004 per px: the same physical shift.
The upstream's left/right camera choice is left out: the simulator records one front camera.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from workbench import defaults
from workbench.errors import ConfigError


@dataclass(frozen=True)
class AugmentConfig:
    """Which augmentation, how strong. ``probability`` 0 turns augmentation off."""

    probability: float = defaults.AUGMENT_PROBABILITY
    translate_x: float = 50.0  # full range in px (shift drawn in [-range/2, range/2])
    translate_y: float = 5.0
    steering_per_px: float = 0.004
    brightness: float = 0.4
    shadow: bool = True
    flip: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ConfigError(f"augmentation probability must be in [0, 1], got {self.probability}")
        if self.translate_x < 0 or self.translate_y < 0 or self.brightness < 0:
            raise ConfigError("augmentation ranges must not be negative")

    def to_dict(self) -> dict:
        return asdict(self)


def random_flip(
    image: np.ndarray, steering: float, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """Mirror left-right with probability 1/2; the steering changes sign."""
    if rng.random() < 0.5:
        return np.ascontiguousarray(image[:, ::-1]), -steering
    return image, steering


def random_translate(
    image: np.ndarray,
    steering: float,
    rng: np.random.Generator,
    range_x: float,
    range_y: float,
    per_px: float,
) -> tuple[np.ndarray, float]:
    """Shift the image; a shift to the right (positive x) adds ``per_px`` steering per px."""
    tx = range_x * (rng.random() - 0.5)
    ty = range_y * (rng.random() - 0.5)
    matrix = np.float32([[1, 0, tx], [0, 1, ty]])
    height, width = image.shape[:2]
    shifted = cv2.warpAffine(image, matrix, (width, height))
    return shifted, steering + tx * per_px


def random_shadow(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Darken the pixels on one side of a random line from the top to the bottom edge."""
    height, width = image.shape[:2]
    x1, x2 = width * rng.random(), width * rng.random()
    ym, xm = np.mgrid[0:height, 0:width]
    # side of the line through (x1, 0) and (x2, height) each pixel is on
    side = (xm - x1) * height - (x2 - x1) * ym > 0
    mask = side if rng.random() < 0.5 else ~side
    hls = cv2.cvtColor(image, cv2.COLOR_RGB2HLS)
    lightness = hls[:, :, 1].astype(np.float32)
    lightness[mask] *= 0.5
    hls[:, :, 1] = lightness.astype(np.uint8)
    return cv2.cvtColor(hls, cv2.COLOR_HLS2RGB)


def random_brightness(image: np.ndarray, rng: np.random.Generator, strength: float) -> np.ndarray:
    """Scale the HSV value by ``1 + strength * (u - 0.5)``, clipped to [0, 255]."""
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    ratio = 1.0 + strength * (rng.random() - 0.5)
    hsv[:, :, 2] = np.clip(hsv[:, :, 2].astype(np.float32) * ratio, 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def augment(
    image: np.ndarray, steering: float, rng: np.random.Generator, config: AugmentConfig
) -> tuple[np.ndarray, float]:
    """All steps on one ``(80, 160, 3)`` RGB uint8 image; returns the new image and steering."""
    if config.flip:
        image, steering = random_flip(image, steering, rng)
    if config.translate_x or config.translate_y:
        image, steering = random_translate(
            image, steering, rng, config.translate_x, config.translate_y, config.steering_per_px
        )
    if config.shadow:
        image = random_shadow(image, rng)
    if config.brightness:
        image = random_brightness(image, rng, config.brightness)
    return image, steering


def augment_batch(
    images: np.ndarray, steering: np.ndarray, rng: np.random.Generator, config: AugmentConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Augment each sample of ``(B, 80, 160, 3)`` uint8 / ``(B,)`` with probability
    ``config.probability``.

    Returns new arrays (the inputs are left as they are).
    """
    out_images = images.copy()
    out_steering = steering.astype(np.float32, copy=True)
    for i in range(len(images)):
        if rng.random() < config.probability:
            out_images[i], new = augment(images[i], float(steering[i]), rng, config)
            out_steering[i] = new
    return out_images, out_steering
