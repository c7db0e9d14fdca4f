"""Per-frame random streams, so that stochastic scores do not depend on batching or machine."""

from __future__ import annotations

import numpy as np
import torch


def frame_seed(seed: int, frame: int) -> int:
    """A 63-bit seed for frame ``frame`` of a run scored with ``seed`` (independent streams)."""
    state = np.random.SeedSequence([int(seed), int(frame)]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


def frame_generator(seed: int, frame: int) -> torch.Generator:
    """A CPU torch generator seeded for one frame."""
    return torch.Generator().manual_seed(frame_seed(seed, frame))
