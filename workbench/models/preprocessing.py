"""The one preprocessing function of DAVE-2, used by training and inference alike.

Camera frames (160x320 RGB) are cropped (sky above, the car's hood below), resized to 80x160,
converted RGB -> YUV and scaled to [-1, 1], as in the paper's replication package.

Difference from upstream: the upstream code calls ``img.astype('uint8') * 255`` on images
already in [0, 255] before ``cv2.cvtColor(..., RGB2YUV)``, which overflows uint8 and in effect
negates the image. Here the conversion is done on the uint8 image itself, correctly.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

INPUT_HEIGHT, INPUT_WIDTH = 80, 160
CROP_TOP, CROP_BOTTOM = 60, 25  # rows removed from a 160-row frame: sky and hood


def preprocess_frame(frame: np.ndarray) -> np.ndarray:
    """One ``(H, W, 3)`` RGB uint8 frame -> ``(80, 160, 3)`` float32 YUV in [-1, 1].

    Frames of another size are cropped proportionally (60/160 top, 25/160 bottom).
    """
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB frame, got {frame.shape} {frame.dtype}")
    height = frame.shape[0]
    top = round(height * CROP_TOP / 160)
    bottom = height - round(height * CROP_BOTTOM / 160)
    cropped = frame[top:bottom]
    resized = cv2.resize(cropped, (INPUT_WIDTH, INPUT_HEIGHT), interpolation=cv2.INTER_AREA)
    yuv = cv2.cvtColor(resized, cv2.COLOR_RGB2YUV)
    return yuv.astype(np.float32) / 127.5 - 1.0


def preprocess_batch(frames: np.ndarray) -> torch.Tensor:
    """``(B, H, W, 3)`` RGB uint8 -> ``(B, 3, 80, 160)`` float32 tensor, the network input."""
    if frames.ndim != 4:
        raise ValueError(f"expected a (B, H, W, 3) batch, got shape {frames.shape}")
    out = np.empty((len(frames), INPUT_HEIGHT, INPUT_WIDTH, 3), dtype=np.float32)
    for i, frame in enumerate(frames):
        out[i] = preprocess_frame(frame)
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()
