"""``workbench export onnx``: the project's DAVE-2 checkpoints as ONNX models with sidecars.

Each network is exported with torch's TorchScript-based ONNX exporter (opset 17, a dynamic
batch dimension; the newer torch.export-based exporter needs onnxscript, which the workbench
does not depend on) and its sidecar states DAVE-2's preprocessing of
:mod:`workbench.models.preprocessing` in the sidecar's terms: rows 60 and 25 of a 160-row frame
cropped (scaled with the frame), area resize to 80 x 160, cv2 RGB -> YUV, ``x / 127.5 - 1``,
NCHW. Every export is checked: onnxruntime's predictions on test frames must equal torch's to
:data:`TOLERANCE`, else nothing is written.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from workbench.errors import ModelError
from workbench.io.atomic import atomic_path
from workbench.models import preprocessing
from workbench.models.dave2 import Dave2
from workbench.models.onnx_models import OnnxSteeringModel, Sidecar

TOLERANCE = 1e-5
OPSET = 17
DAVE2_INPUT = {
    "layout": "NCHW",
    "height": preprocessing.INPUT_HEIGHT,
    "width": preprocessing.INPUT_WIDTH,
    "colour": "YUV",
    "scale": "divide by 127.5, minus 1",
    "crop": [preprocessing.CROP_TOP, preprocessing.CROP_BOTTOM],
    "crop_of_height": 160,
    "resize": "area",
}


def dave2_sidecar(source: str, sha256: str) -> dict[str, Any]:
    """The sidecar of an exported DAVE-2: its input, its output, and where it came from."""
    return {
        "input": DAVE2_INPUT,
        "output": "steering",
        "exported_from": {"checkpoint": source, "sha256": sha256, "architecture": "dave2"},
    }


def test_frames(count: int = 4, seed: int = 0) -> np.ndarray:
    """Random 160 x 320 RGB frames (the simulator's size) to compare the two runtimes on."""
    return np.random.default_rng(seed).integers(0, 256, (count, 160, 320, 3), dtype=np.uint8)


def export_dave2(model: Dave2, out: Path, sidecar: dict[str, Any]) -> float:
    """Write ``out`` (``.onnx``) and its sidecar; returns the largest |onnx - torch| on
    :func:`test_frames`.

    Raises:
        ModelError: the exported model differs from torch by more than :data:`TOLERANCE`
            (nothing is left at ``out``).
    """
    model = model.eval()
    Sidecar.parse(sidecar, f"{out.with_suffix('.json')}")
    with atomic_path(out) as tmp:
        _torch_export(model, str(tmp))
        text = json.dumps(sidecar, indent=2) + "\n"
        tmp.with_suffix(".json").write_text(text)
        try:
            difference = _difference(model, tmp)
        finally:
            tmp.with_suffix(".json").unlink(missing_ok=True)
        if difference > TOLERANCE:
            raise ModelError(
                f"{out}: the exported model's predictions differ from torch's by {difference:.2e}"
                f" (> {TOLERANCE:g}); not written"
            )
        with atomic_path(out.with_suffix(".json")) as card:  # the sidecar first, then the model
            card.write_text(text)
    return difference


def onnx_graph(model: torch.nn.Module) -> bytes:
    """``model`` (DAVE-2's ``(B, 3, 80, 160)`` input, any outputs per frame) as an ONNX model
    in memory, exported as :func:`export_dave2` exports (input ``input``, output ``steering``,
    a dynamic batch dimension)."""
    buffer = io.BytesIO()
    _torch_export(model.eval(), buffer)
    return buffer.getvalue()


def _torch_export(model: torch.nn.Module, target: str | io.BytesIO) -> None:
    example = torch.zeros(1, 3, preprocessing.INPUT_HEIGHT, preprocessing.INPUT_WIDTH)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter announces its deprecation
        torch.onnx.export(  # a file object is documented too; the stubs lack it
            model, (example,), target, dynamo=False, opset_version=OPSET,  # type: ignore[arg-type]
            input_names=["input"], output_names=["steering"],
            dynamic_axes={"input": {0: "batch"}, "steering": {0: "batch"}},
        )  # fmt: skip


def _difference(model: Dave2, onnx_file: Path) -> float:
    frames = test_frames()
    with torch.inference_mode():
        expected = model(preprocessing.preprocess_batch(frames)).view(-1).double().numpy()
    found = OnnxSteeringModel(onnx_file).predict(frames)
    return float(np.max(np.abs(found - expected)))
