"""Driving models in ONNX (how Keras, TensorFlow and PyTorch models travel: tf2onnx, torch.onnx),
run with onnxruntime on the CPU.

A model is ``NAME.onnx`` with a JSON sidecar ``NAME.json`` that states what its input and output
are, e.g.::

    {"input": {"layout": "NHWC", "height": 66, "width": 200, "colour": "RGB",
               "scale": "divide by 255", "crop": null, "resize": "bilinear"},
     "output": "steering"}

The camera frame (RGB uint8) is turned into the input in this order: ``crop`` (``[top,
bottom]``: pixel rows removed above and below; with ``crop_of_height`` the rows are those of a
frame that many rows high and scale with the frame, as DAVE-2's), ``resize`` to ``height`` x
``width`` (``bilinear``, ``area`` or ``nearest``, cv2's), ``colour`` (``RGB``, ``BGR`` or ``YUV``,
cv2's RGB->YUV on uint8), ``scale`` (``divide by 255``, ``divide by 127.5, minus 1`` or ``none``)
and ``layout`` (``NHWC`` or ``NCHW``). ``output`` is ``steering``: the model's first output (or
``output_tensor``), value ``output_index`` (default 0) of each frame's row, in [-1, 1], + = right.

onnxruntime runs with as many intra-op threads as torch would use at that moment (so
``simulate --threads`` and ``OMP_NUM_THREADS`` apply alike) and, like torch's OpenMP threads
under the command line's passive wait policy, threads that sleep instead of spinning.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from workbench.errors import ModelError

SUFFIX = ".onnx"
LAYOUTS = ("NHWC", "NCHW")
COLOURS = ("RGB", "BGR", "YUV")
SCALES = {
    "divide by 255": (1.0 / 255.0, 0.0),
    "divide by 127.5, minus 1": (1.0 / 127.5, -1.0),
    "none": (1.0, 0.0),
}
RESIZES = {"bilinear": cv2.INTER_LINEAR, "area": cv2.INTER_AREA, "nearest": cv2.INTER_NEAREST}
OUTPUTS = ("steering",)


@dataclass(frozen=True)
class InputSpec:
    """The ``input`` object of a sidecar (see the module docstring)."""

    layout: str
    height: int
    width: int
    colour: str = "RGB"
    scale: str = "divide by 255"
    crop: tuple[int, int] | None = None
    crop_of_height: int | None = None
    resize: str = "bilinear"

    def check(self, where: str) -> None:
        """Raise a :class:`ModelError` naming ``where`` and the key for a bad value."""
        for key, value, allowed in (
            ("layout", self.layout, LAYOUTS),
            ("colour", self.colour, COLOURS),
            ("scale", self.scale, tuple(SCALES)),
            ("resize", self.resize, tuple(RESIZES)),
        ):
            if value not in allowed:
                raise ModelError(
                    f"{where}: input.{key} is {value!r}; expected one of "
                    f"{', '.join(repr(a) for a in allowed)}"
                )
        for key in ("height", "width"):
            value = getattr(self, key)
            if not isinstance(value, int) or value < 1:
                raise ModelError(f"{where}: input.{key} must be a positive integer, got {value!r}")
        if self.crop is not None and (
            len(self.crop) != 2 or any(not isinstance(r, int) or r < 0 for r in self.crop)
        ):
            raise ModelError(
                f"{where}: input.crop must be null or [top, bottom] rows (integers >= 0), "
                f"got {list(self.crop)!r}"
            )

    def rows(self, height: int) -> tuple[int, int]:
        """(first, end) rows kept of a frame ``height`` rows high."""
        if self.crop is None:
            return 0, height
        top, bottom = self.crop
        if self.crop_of_height:
            top = round(height * top / self.crop_of_height)
            bottom = round(height * bottom / self.crop_of_height)
        if top + bottom >= height:
            raise ModelError(f"input.crop {list(self.crop)} leaves no rows of a {height}-row frame")
        return top, height - bottom

    def prepare(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` RGB uint8 -> the network input (float32, or uint8 for ``none``)."""
        scale, offset = SCALES[self.scale]
        batch = np.empty((len(frames), self.height, self.width, 3), dtype=np.float32)
        for i, frame in enumerate(frames):
            first, end = self.rows(frame.shape[0])
            image = frame[first:end]
            if image.shape[:2] != (self.height, self.width):
                image = cv2.resize(
                    image, (self.width, self.height), interpolation=RESIZES[self.resize]
                )
            if self.colour == "BGR":
                image = image[:, :, ::-1]
            elif self.colour == "YUV":
                image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2YUV)
            batch[i] = image.astype(np.float32) * np.float32(scale) + np.float32(offset)
        if self.layout == "NCHW":
            batch = batch.transpose(0, 3, 1, 2)
        return np.ascontiguousarray(batch)


@dataclass(frozen=True)
class Sidecar:
    """A parsed sidecar: the input, and which output value is the steering."""

    input: InputSpec
    output: str = "steering"
    output_tensor: str | None = None
    output_index: int = 0

    @classmethod
    def read(cls, model: Path) -> Sidecar:
        """The sidecar ``NAME.json`` beside ``NAME.onnx``."""
        path = model.with_suffix(".json")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ModelError(
                f"{model}: no sidecar {path.name} beside it (a JSON object stating the model's "
                'input and output, e.g. {"input": {"layout": "NHWC", "height": 66, ...}, '
                '"output": "steering"}; see docs/byo-data.md)'
            ) from None
        except ValueError as error:
            raise ModelError(f"{path}: not valid JSON ({error})") from None
        return cls.parse(data, str(path))

    @classmethod
    def parse(cls, data: Any, where: str) -> Sidecar:
        """Validate a sidecar's JSON object (errors name ``where`` and the key)."""
        if not isinstance(data, dict) or not isinstance(data.get("input"), dict):
            raise ModelError(f"{where}: expected a JSON object with an 'input' object")
        fields = InputSpec.__dataclass_fields__
        raw = dict(data["input"])
        unknown = sorted(set(raw) - set(fields))
        missing = [k for k in ("layout", "height", "width") if k not in raw]
        if unknown or missing:
            raise ModelError(
                f"{where}: input has unknown keys {unknown} / lacks {missing}; "
                f"its keys: {', '.join(fields)}"
            )
        if raw.get("crop") is not None:
            raw["crop"] = tuple(raw["crop"]) if isinstance(raw["crop"], list) else (raw["crop"],)
        spec = InputSpec(**raw)
        spec.check(where)
        output = data.get("output", "steering")
        if output not in OUTPUTS:
            raise ModelError(f"{where}: output is {output!r}; expected 'steering'")
        index = data.get("output_index", 0)
        if not isinstance(index, int) or index < 0:
            raise ModelError(f"{where}: output_index must be an integer >= 0, got {index!r}")
        return cls(spec, output, data.get("output_tensor"), index)


def session_options() -> Any:
    """onnxruntime options with torch's current thread count and no spinning (unless the
    user asked OpenMP for an active wait)."""
    import onnxruntime as ort
    import torch

    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    spinning = os.environ.get("OMP_WAIT_POLICY", "").upper() == "ACTIVE"
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    return options


class OnnxSteeringModel:
    """One ``.onnx`` driving model with its sidecar: frames -> steering per frame.

    The onnxruntime session is made on first use, so that it takes the thread count in force
    where the model runs (``simulate --threads`` sets torch's around the drive).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ModelError(f"{self.path}: no such ONNX model")
        self.sidecar = Sidecar.read(self.path)
        self._session: Any = None
        self._threads = 0

    def _ready(self) -> Any:
        import onnxruntime as ort
        import torch

        if self._session is None or self._threads != torch.get_num_threads():
            try:
                self._session = ort.InferenceSession(
                    str(self.path), sess_options=session_options(),
                    providers=["CPUExecutionProvider"],
                )  # fmt: skip
            except Exception as error:  # noqa: BLE001 - onnxruntime raises its own types
                raise ModelError(f"{self.path}: onnxruntime cannot load it ({error})") from None
            self._threads = torch.get_num_threads()
            inputs = self._session.get_inputs()
            if len(inputs) != 1:
                raise ModelError(f"{self.path}: expected one input, the model has {len(inputs)}")
            self._input = inputs[0]
            names = [o.name for o in self._session.get_outputs()]
            wanted = self.sidecar.output_tensor or names[0]
            if wanted not in names:
                raise ModelError(
                    f"{self.path}: sidecar output_tensor {wanted!r} is not an output of the "
                    f"model ({', '.join(names)})"
                )
            self._output = wanted
        return self._session

    def predict(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` RGB uint8 -> ``(B,)`` float64 steering as the model outputs it."""
        session = self._ready()
        x = self.sidecar.input.prepare(frames)
        if "uint8" in self._input.type:
            x = np.clip(np.rint(x), 0, 255).astype(np.uint8)
        batch_dim = self._input.shape[0] if self._input.shape else None
        chunks = [x[i : i + 1] for i in range(len(x))] if batch_dim == 1 else [x]
        rows = []
        for chunk in chunks:
            try:
                (y,) = session.run([self._output], {self._input.name: chunk})
            except Exception as error:  # noqa: BLE001
                raise ModelError(
                    f"{self.path}: onnxruntime failed on an input of shape {chunk.shape} "
                    f"(the sidecar's input: {self.sidecar.input}): {error}"
                ) from None
            rows.append(np.asarray(y, dtype=np.float64).reshape(len(chunk), -1))
        values = np.concatenate(rows)
        index = self.sidecar.output_index
        if index >= values.shape[1] or not np.all(np.isfinite(values[:, index])):
            raise ModelError(
                f"{self.path}: output {self._output} has {values.shape[1]} value(s) per frame "
                f"(output_index {index}), or a non-finite one"
            )
        return values[:, index]

    def file_bytes(self) -> int:
        """Size of the model file (what stands for its weights' bytes)."""
        return self.path.stat().st_size


def is_onnx(path: str | Path) -> bool:
    """Whether ``path`` is an ``.onnx`` file, or a folder of ``.onnx`` models without DAVE-2
    ``member_*.safetensors`` checkpoints (those take precedence)."""
    path = Path(path)
    if path.is_dir():
        return not any(path.glob("member_*.safetensors")) and any(path.glob(f"*{SUFFIX}"))
    return path.suffix == SUFFIX


def onnx_members(path: str | Path) -> list[Path]:
    """The ``.onnx`` files of a folder, sorted by name, or the file itself."""
    path = Path(path)
    if not path.is_dir():
        return [path]
    members = sorted(path.glob(f"*{SUFFIX}"))
    if not members:
        raise ModelError(f"{path}: no .onnx models in this folder")
    return members


def onnx_sha256(path: str | Path) -> str:
    """sha256 of a model and its sidecar (both decide the predictions); for a folder the
    sha256 of its members' hashes joined by newlines, in member order."""
    digests = []
    for member in onnx_members(path):
        digest = hashlib.sha256()
        for part in (member, member.with_suffix(".json")):
            if part.exists():
                digest.update(part.read_bytes())
        digests.append(digest.hexdigest())
    if Path(path).is_dir():
        return hashlib.sha256("\n".join(digests).encode()).hexdigest()
    return digests[0]


class OnnxDriver:
    """Drives with the mean steering of one or more ONNX models (clipped to [-1, 1]); the
    simulator's ``Driver`` protocol by duck typing, as
    :class:`~workbench.models.driving.Dave2Driver`."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        self.models = [OnnxSteeringModel(member) for member in onnx_members(path)]
        self.name = path.name if path.is_dir() else path.with_suffix("").name
        self.sha256 = onnx_sha256(path)

    def reset(self, seed: int | None = None) -> None:
        """Deterministic models: nothing to reseed."""

    def predict(self, frames: np.ndarray) -> np.ndarray:
        """``(B, H, W, 3)`` RGB uint8 -> ``(B,)`` steering in [-1, 1]."""
        steering = np.mean([model.predict(frames) for model in self.models], axis=0)
        return np.clip(steering, -1.0, 1.0)

    def act(self, obs: Any) -> float:
        """Steering for one observation (``obs.image``: RGB uint8)."""
        return float(self.predict(np.asarray(obs.image)[None])[0])

    def __repr__(self) -> str:
        return f"OnnxDriver({self.name!r}, models={len(self.models)})"
