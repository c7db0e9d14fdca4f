"""Arithmetic cost of the scorers (floating-point operations per frame), for the RQ4 benchmark.

A multiply-add counts as two operations. Only convolutions and dense layers are counted
(activations, dropout masks and preprocessing are left out), so these are lower bounds.
"""

from __future__ import annotations

from functools import cache

import torch
from torch import nn


@cache
def dave2_layer_flops() -> dict[str, int]:
    """FLOPs of one DAVE-2 forward pass on one 80x160 frame, per layer (``conv1`` ... ``fc4``)."""
    from workbench.models.dave2 import CONV_LAYERS, DENSE_LAYERS, Dave2
    from workbench.models.preprocessing import INPUT_HEIGHT, INPUT_WIDTH

    model = Dave2()
    flops: dict[str, int] = {}

    def hook(name: str):
        def record(module: nn.Module, _inputs: tuple, output: torch.Tensor) -> None:
            if isinstance(module, nn.Conv2d):
                per_output = (
                    module.in_channels
                    // module.groups
                    * module.kernel_size[0]
                    * module.kernel_size[1]
                )
                flops[name] = 2 * per_output * output[0].numel()
            else:
                flops[name] = 2 * module.in_features * module.out_features

        return record

    handles = [getattr(model, n).register_forward_hook(hook(n)) for n in CONV_LAYERS + DENSE_LAYERS]
    with torch.inference_mode():
        model(torch.zeros(1, 3, INPUT_HEIGHT, INPUT_WIDTH))
    for handle in handles:
        handle.remove()
    return flops


def dave2_flops(skip: tuple[str, ...] = ()) -> int:
    """FLOPs of one DAVE-2 forward pass per frame, without the layers in ``skip``."""
    return sum(v for k, v in dave2_layer_flops().items() if k not in skip)
