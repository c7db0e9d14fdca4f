"""How a scorer holds its network: eval mode, no gradients, channels-last weights."""

from __future__ import annotations

from typing import TypeVar

import torch
from torch import nn

M = TypeVar("M", bound=nn.Module)


def frozen_channels_last(model: M) -> M:
    """``model`` itself, in eval mode, without gradients, its weights channels-last (NHWC
    convolutions are 1.3-2x faster on CPU here than NCHW, fused or not)."""
    frozen = model.eval().requires_grad_(False)
    # torch documents Module.to(memory_format=...); its type stubs lack the keyword
    return frozen.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
