"""The one preprocessing function of DAVE-2, used by training and inference alike.

Camera frames (160x320 RGB) are cropped (sky above, the car's hood below), resized to 80x160,
converted RGB -> YUV and scaled to [-1, 1], as in the paper's replication package.

It is split in two steps so that training can augment between them, on the small image:
:func:`crop_resize` (uint8 RGB 80x160) and :func:`to_network_input` (YUV in [-1, 1]).
:func:`preprocess_frame` / :func:`preprocess_batch` are their composition, the network's input
at inference; training calls the same two functions with augmentation in between.

Difference from upstream: the upstream code calls ``img.astype('uint8') * 255`` on images
already in [0, 255] before ``cv2.cvtColor(..., RGB2YUV)``. The product wraps around modulo 256
(``x * 255 = -x mod 256``), so the network in effect sees the negated image (``256 - x`` for
``x > 0``) converted to YUV. Here the conversion is done on the uint8 image itself, correctly;
checkpoints trained upstream therefore do not transfer without retraining.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

INPUT_HEIGHT, INPUT_WIDTH = 80, 160
CROP_TOP, CROP_BOTTOM = 60, 25  # rows removed from a 160-row frame: sky and hood
DESCRIPTION = {
    "crop_top_rows_of_160": CROP_TOP,
    "crop_bottom_rows_of_160": CROP_BOTTOM,
    "resize": [INPUT_HEIGHT, INPUT_WIDTH],
    "interpolation": "INTER_AREA",
    "colour": "RGB->YUV (cv2, uint8, no upstream overflow)",
    "scale": "x / 127.5 - 1",
    "layout": "NCHW float32",
}


def _check_frame(frame: np.ndarray) -> None:
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB frame, got {frame.shape} {frame.dtype}")


def crop_resize(frame: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` RGB uint8 -> ``(80, 160, 3)`` RGB uint8: sky and hood cropped, resized.

    Frames of another size are cropped proportionally (60/160 top, 25/160 bottom).
    """
    _check_frame(frame)
    height = frame.shape[0]
    top = round(height * CROP_TOP / 160)
    bottom = height - round(height * CROP_BOTTOM / 160)
    cropped = frame[top:bottom]
    if cropped.shape[:2] == (INPUT_HEIGHT, INPUT_WIDTH):
        return np.ascontiguousarray(cropped)
    return cv2.resize(cropped, (INPUT_WIDTH, INPUT_HEIGHT), interpolation=cv2.INTER_AREA)


def to_network_input(small: np.ndarray) -> np.ndarray:
    """``(80, 160, 3)`` RGB uint8 (from :func:`crop_resize`) -> ``(80, 160, 3)`` float32 YUV
    in [-1, 1]."""
    if small.shape != (INPUT_HEIGHT, INPUT_WIDTH, 3) or small.dtype != np.uint8:
        raise ValueError(
            f"expected an (80, 160, 3) uint8 RGB image, got {small.shape} {small.dtype}"
        )
    yuv = cv2.cvtColor(small, cv2.COLOR_RGB2YUV)
    return yuv.astype(np.float32) * (1.0 / 127.5) - 1.0


def resize_whole_frame(frame: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` RGB uint8 -> ``(80, 160, 3)`` RGB uint8: the whole frame (no crop) resized.

    What upstream's ``utils.resize`` does to the frames that SelfOracle and ThirdEye's saliency
    see. Its ``cv2.resize(image, size, cv2.INTER_AREA)`` passes the flag as ``dst``, not as
    ``interpolation``, so it resizes bilinearly; so does this (for the simulator's 160x320 frames,
    an exact 2x reduction, bilinear and area give the same bytes).
    """
    _check_frame(frame)
    if frame.shape[:2] == (INPUT_HEIGHT, INPUT_WIDTH):
        return np.ascontiguousarray(frame)
    return cv2.resize(frame, (INPUT_WIDTH, INPUT_HEIGHT), interpolation=cv2.INTER_LINEAR)


def preprocess_frame(frame: np.ndarray) -> np.ndarray:
    """One ``(H, W, 3)`` RGB uint8 frame -> ``(80, 160, 3)`` float32 YUV in [-1, 1]."""
    return to_network_input(crop_resize(frame))


def small_batch_to_tensor(smalls: np.ndarray) -> torch.Tensor:
    """``(B, 80, 160, 3)`` RGB uint8 crops -> ``(B, 3, 80, 160)`` float32 network input."""
    out = np.empty((len(smalls), INPUT_HEIGHT, INPUT_WIDTH, 3), dtype=np.float32)
    for i, small in enumerate(smalls):
        out[i] = to_network_input(small)
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()


def preprocess_batch(frames: np.ndarray) -> torch.Tensor:
    """``(B, H, W, 3)`` RGB uint8 -> ``(B, 3, 80, 160)`` float32 tensor, the network input."""
    if frames.ndim != 4:
        raise ValueError(f"expected a (B, H, W, 3) batch, got shape {frames.shape}")
    out = np.empty((len(frames), INPUT_HEIGHT, INPUT_WIDTH, 3), dtype=np.float32)
    for i, frame in enumerate(frames):
        out[i] = preprocess_frame(frame)
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()
