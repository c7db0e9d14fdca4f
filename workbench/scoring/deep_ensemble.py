"""Deep Ensembles (Lakshminarayanan et al. 2017): the variance of N independently trained DAVE-2s.

Score of a frame: the variance across members of the predicted steering, ddof 0 by default
(population variance). The upstream *offline* evaluation of the replication package computed the
ensemble variance with ddof=1 (``np.var(..., ddof=1)`` over the member predictions); set
``ddof=1`` to reproduce its numbers exactly (it multiplies every score by N / (N - 1), which
leaves thresholds fitted on the same scores and all detection decisions unchanged).

The members run as one fused network: the first convolution of all members is one convolution
with N x 24 filters on the shared input, the other convolutions are grouped convolutions with one
group per member, and the dense layers are batched matrix products over stacked member weights.
:func:`loop_predictions` is the plain loop over members that the fused network must equal.
With ``engine=onnxruntime`` the loop (:class:`MemberLoop`) is exported to one ONNX graph in
memory and onnxruntime runs it (:class:`~workbench.scoring.onnx_ensemble.OnnxRuntimeNetwork`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from workbench.errors import ConfigError, ModelError
from workbench.scoring.base import (
    MAIN_OUTPUT,
    BenchCase,
    FrameScores,
    check_frames,
    sample_statistics,
)
from workbench.scoring.layout import frozen_channels_last

DEFAULT_MODELS = "sample_logs/models/dave2-de5"
ENGINES = ("torch", "onnxruntime")
TRAIN_HINT = "workbench train dave2 ... --members 5 (see docs/models.md)"


@dataclass(frozen=True)
class DeepEnsembleConfig:
    """Configuration of the ``deep_ensemble`` scorer.

    Attributes:
        model: ensemble folder of ``member_*.safetensors``, or of ``.onnx`` models with their
            sidecars (or ``sample:NAME``; relative paths as
            :func:`workbench.resources.resolve_model` says).
        members: use the first ``members`` members (0 = all in the folder).
        ddof: delta degrees of freedom of the variance (0 default; upstream offline used 1).
        fused: run the members as one fused network (True) or as a loop over models.
        fused_max_frames: with ``fused``, chunks of at most this many frames run fused and
            larger ones run the loop (0: every chunk fused). Measured here
            (``bench/bench_ensemble.py``, DE5, 1 and 2 threads): fused is 1.2-1.9x faster than
            the loop for one frame (the online monitor's batch), the loop 1.15-1.8x faster from
            8 frames on (oneDNN's grouped convolutions lose to N plain ones once a chunk has
            enough work); at 2-4 frames the runs disagreed, so the default fuses only where
            every run favoured it.
        max_rows: frames x members computed at once (bounds memory and keeps the
            activations in cache: small chunks measured fastest; does not change results).
        engine: what runs the members of ``member_*.safetensors`` checkpoints: ``torch``
            (default; fused or a loop as ``fused`` says) or ``onnxruntime`` (the loop over
            members exported to one ONNX graph in memory; ``fused`` does not apply). The
            scores agree to float rounding (tested to 1e-5 relative). ``.onnx`` members
            always run with onnxruntime, each as its sidecar says.
    """

    # Left out of the scorer record while at their default, so that adding them did not
    # change the records of derived logs written before (which resume would recompute).
    RECORD_OMITS_DEFAULTS: ClassVar[tuple[str, ...]] = ("engine",)

    model: str = DEFAULT_MODELS
    members: int = 0
    ddof: int = 0
    fused: bool = True
    fused_max_frames: int = 1
    max_rows: int = 100
    engine: str = "torch"

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ConfigError(
                f"deep_ensemble: engine must be one of {', '.join(ENGINES)}, got {self.engine!r}"
            )
        if self.members < 0:
            raise ConfigError(f"deep_ensemble: members must be >= 0 (0 = all), got {self.members}")
        if self.ddof not in (0, 1):
            raise ConfigError(f"deep_ensemble: ddof must be 0 or 1, got {self.ddof}")
        if self.max_rows < 1:
            raise ConfigError(f"deep_ensemble: max_rows must be >= 1, got {self.max_rows}")
        if self.fused_max_frames < 0:
            raise ConfigError(
                "deep_ensemble: fused_max_frames must be >= 0 (0 = always fused), "
                f"got {self.fused_max_frames}"
            )


class FusedDave2Ensemble(nn.Module):
    """N DAVE-2 members as one network: ``(B, 3, 80, 160)`` -> ``(B, N)`` steering predictions."""

    def __init__(self, members: list[nn.Module]) -> None:
        super().__init__()
        from workbench.models.dave2 import CONV_LAYERS, DENSE_LAYERS

        n = len(members)
        activations = {m.config.activation for m in members}
        if len(activations) != 1:
            raise ModelError(
                "deep_ensemble: members use different activations "
                f"({', '.join(sorted(activations))}); cannot fuse them"
            )
        self.n_members = n
        self.act = members[0].act
        convs = []
        for index, name in enumerate(CONV_LAYERS):
            layers = [getattr(m, name) for m in members]
            first = layers[0]
            # conv1 reads the shared input: one convolution with all members' filters;
            # the later ones read each member's own channels: one group per member.
            groups = 1 if index == 0 else n
            conv = nn.Conv2d(
                first.in_channels * (1 if index == 0 else n),
                first.out_channels * n,
                first.kernel_size,
                stride=first.stride,
                groups=groups,
            )
            conv.weight.data = torch.cat([layer.weight.data for layer in layers]).contiguous()
            conv.bias.data = torch.cat([layer.bias.data for layer in layers]).contiguous()
            convs.append(conv)
        self.convs = nn.ModuleList(convs)
        weights, biases = [], []
        for name in DENSE_LAYERS:
            layers = [getattr(m, name) for m in members]
            # (N, in, out) so that x (N, B, in) @ W gives (N, B, out)
            weights.append(
                nn.Parameter(torch.stack([layer.weight.data.t() for layer in layers]).contiguous())
            )
            biases.append(
                nn.Parameter(
                    torch.stack([layer.bias.data for layer in layers])[:, None, :].contiguous()
                )
            )
        self.weights = nn.ParameterList(weights)
        self.biases = nn.ParameterList(biases)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv in self.convs:
            x = self.act(conv(x))
        batch = x.shape[0]
        h = x.reshape(batch, self.n_members, -1).transpose(0, 1)  # (N, B, 64*3*13), member-major
        last = len(self.weights) - 1
        for index, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(bias, h, weight)
            if index < last:
                h = self.act(h)
        return h[:, :, 0].t()


class MemberLoop(nn.Module):
    """The loop over members as one module, ``(B, 3, 80, 160)`` -> ``(B, N)`` (so that it
    exports as one ONNX graph)."""

    def __init__(self, members: list[nn.Module]) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([m(x) for m in self.members], dim=1)


def loop_predictions(members: list[nn.Module], x: torch.Tensor) -> torch.Tensor:
    """The reference: ``(B, 3, 80, 160)`` -> ``(B, N)`` by running each member in turn."""
    with torch.inference_mode():
        return torch.cat([m(x) for m in members], dim=1)


class DeepEnsembleScorer:
    """Variance across the members of a DAVE-2 ensemble.

    Args:
        config: the configuration.
        members: the member networks (:class:`~workbench.models.dave2.Dave2`), at least 2.
    """

    name = "deep_ensemble"
    outputs = (MAIN_OUTPUT,)

    def __init__(self, config: DeepEnsembleConfig, members: list[nn.Module]) -> None:
        from workbench.models.dave2 import Dave2

        if len(members) < 2:
            raise ModelError(f"deep_ensemble needs at least 2 members, got {len(members)}")
        for i, member in enumerate(members):
            if not isinstance(member, Dave2):
                raise ModelError(
                    f"deep_ensemble member {i} is a {type(member).__name__}, expected a DAVE-2"
                )
        if len(members) - config.ddof < 1:
            raise ConfigError(
                f"deep_ensemble: ddof={config.ddof} needs more than {config.ddof} members"
            )
        self.config = config
        # channels_last (NHWC) convolutions are 1.3-2x faster on CPU than NCHW here, fused or not
        self.members = [frozen_channels_last(m) for m in members]
        self.onnx: Any = None  # an OnnxRuntimeNetwork with engine=onnxruntime
        self.fused: nn.Module | None = None
        if config.engine == "onnxruntime":
            from workbench.scoring.onnx_ensemble import OnnxRuntimeNetwork

            self.onnx = OnnxRuntimeNetwork(MemberLoop(self.members))
        elif config.fused:
            self.fused = frozen_channels_last(FusedDave2Ensemble(self.members))

    @classmethod
    def from_files(cls, config: DeepEnsembleConfig, root: Path | None) -> Any:
        """The members' checkpoints as a (fused) torch ensemble; ``.onnx`` members as an
        :class:`~workbench.scoring.onnx_ensemble.OnnxDeepEnsembleScorer`."""
        from workbench.models.checkpoints import load_checkpoint
        from workbench.models.onnx_models import SUFFIX, OnnxSteeringModel

        paths = member_paths(config, root)
        if paths[0].suffix == SUFFIX:
            from workbench.scoring.onnx_ensemble import OnnxDeepEnsembleScorer

            return OnnxDeepEnsembleScorer(config, [OnnxSteeringModel(p) for p in paths])
        members = [load_checkpoint(path, expect="dave2")[0] for path in paths]
        return cls(config, members)

    @staticmethod
    def model_paths(config: Any, root: Path | None) -> list[Path]:
        """The model files ``config`` selects (without loading them); an ONNX member's sidecar
        too (it decides the member's input)."""
        paths = member_paths(config, root)
        sidecars = [p.with_suffix(".json") for p in paths if p.suffix == ".onnx"]
        return paths + [p for p in sidecars if p.exists()]

    @classmethod
    def with_random_weights(cls, config: DeepEnsembleConfig) -> DeepEnsembleScorer:
        """``config.members`` randomly initialised DAVE-2 members (benchmarks)."""
        from workbench.models.dave2 import Dave2

        if config.members < 1:
            raise ConfigError("deep_ensemble: random weights need members >= 1")
        return cls(config, [Dave2() for _ in range(config.members)])

    def torch_equivalent(self) -> DeepEnsembleScorer:
        """The same members run by torch (the benchmark counts layer outputs on it)."""
        if self.onnx is None:
            return self
        return DeepEnsembleScorer(replace(self.config, engine="torch"), self.members)

    def model_bytes(self) -> int:
        """fp32 bytes of the member checkpoints (not of the fused copy)."""
        return sum(p.numel() * p.element_size() for m in self.members for p in m.parameters())

    @property
    def n_members(self) -> int:
        return len(self.members)

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def predictions(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` uint8 -> ``(B, N)`` member predictions."""
        from workbench.models.preprocessing import preprocess_batch

        frames = check_frames(frames)
        per_chunk = max(1, self.config.max_rows // self.n_members)
        out = np.empty((len(frames), self.n_members), dtype=np.float64)
        with torch.inference_mode():
            x = preprocess_batch(frames)
            for start in range(0, len(frames), per_chunk):
                chunk = x[start : start + per_chunk]
                if self.onnx is not None:  # onnxruntime takes NCHW
                    out[start : start + len(chunk)] = self.onnx(chunk)
                    continue
                chunk = chunk.contiguous(memory_format=torch.channels_last)
                fused = self.fused if self._runs_fused(len(chunk)) else None
                y = fused(chunk) if fused is not None else loop_predictions(self.members, chunk)
                out[start : start + len(chunk)] = y.double().numpy()
        return out

    def _runs_fused(self, frames: int) -> bool:
        limit = self.config.fused_max_frames
        return self.fused is not None and (limit == 0 or frames <= limit)

    def score(self, frames: np.ndarray) -> Mapping[str, FrameScores]:
        """Per frame: variance across members (score), mean, std; n_samples = N."""
        return {MAIN_OUTPUT: sample_statistics(self.predictions(frames), ddof=self.config.ddof)}

    @classmethod
    def estimated_flops(cls, config: DeepEnsembleConfig, root: Path | None) -> int:
        """FLOPs per frame from the member files the config selects, none of them loaded: a
        DAVE-2 pass per member (for ``.onnx`` members a stand-in: their graphs are not read)."""
        from workbench.scoring.cost import dave2_flops

        return len(member_paths(config, root)) * dave2_flops()

    def flops_per_frame(self) -> int:
        from workbench.scoring.cost import dave2_flops

        return self.n_members * dave2_flops()


def member_paths(config: DeepEnsembleConfig, root: Path | None) -> list[Path]:
    """The member checkpoints the configuration selects (``.onnx`` files of a folder without
    ``member_*.safetensors``)."""
    from workbench.models.checkpoints import ensemble_members
    from workbench.models.onnx_models import is_onnx, onnx_members
    from workbench.scoring.base import model_file

    folder = model_file(config.model, root, "DAVE-2 ensemble", TRAIN_HINT)
    paths = onnx_members(folder) if is_onnx(folder) else ensemble_members(folder)
    if config.members:
        if config.members > len(paths):
            raise ConfigError(
                f"deep_ensemble: members={config.members} but {folder} holds {len(paths)}"
            )
        paths = paths[: config.members]
    return paths


_BENCH_VARIANTS: dict[str, dict[str, Any]] = {  # name suffix -> config options
    "": {},  # the default: fused for single frames
    "_fused": {"fused_max_frames": 0},  # the fused network at every batch size
    "_loop": {"fused": False, "fused_max_frames": 0},  # the plain loop over members
    "_onnx": {"engine": "onnxruntime", "fused": False},  # the loop, run by onnxruntime
}


def _bench_case(members: int, suffix: str, quick: bool) -> BenchCase:
    config = DeepEnsembleConfig(members=members, **_BENCH_VARIANTS[suffix])
    baseline = None if suffix == "_loop" else f"de{members}_loop"
    return BenchCase(f"de{members}{suffix}", config, size=members, quick=quick, baseline=baseline)


# the default, the fused network everywhere, the plain loop and onnxruntime's loop, at 5, 10
# and 50 members; the quick set (CI, tests) has DE5's torch cases
BENCH_CASES = tuple(
    _bench_case(n, suffix, quick=n == 5 and suffix != "_onnx")
    for n in (5, 10, 50)
    for suffix in _BENCH_VARIANTS
)


def default_label(config: DeepEnsembleConfig, root: Path | None) -> str:
    """``de<N>``, N the members the configuration selects."""
    return f"de{len(member_paths(config, root))}"


CONFIG = DeepEnsembleConfig
SCORER = DeepEnsembleScorer
