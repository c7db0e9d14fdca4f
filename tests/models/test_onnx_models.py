"""ONNX driving models with JSON sidecars: tiny hand-written graphs whose outputs are known in
closed form (members "not made by the project"), the sidecar's preprocessing, the ensemble's
variance, the driver, and the export of the project's torch models (equal to 1e-5)."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper
from typer.testing import CliRunner

from cli.main import app
from workbench.errors import ModelError
from workbench.io import read_frame_table
from workbench.models.checkpoints import save_checkpoint
from workbench.models.dave2 import Dave2
from workbench.models.onnx_models import InputSpec, OnnxDriver, OnnxSteeringModel, Sidecar
from workbench.scoring.registry import parse_scorer_spec

runner = CliRunner()
SIDECAR = {
    "input": {"layout": "NHWC", "height": 4, "width": 6, "colour": "RGB", "scale": "none",
              "crop": None, "resize": "bilinear"},
    "output": "steering",
}  # fmt: skip


def affine_of_mean(path, a: float, b: float, *, batch="N", dtype=TensorProto.FLOAT, sidecar=None):
    """``steering = a * mean(pixels) + b``, an ONNX graph written by hand with onnx.helper."""
    x = helper.make_tensor_value_info("image", dtype, [batch, 4, 6, 3])
    y = helper.make_tensor_value_info("angle", TensorProto.FLOAT, [batch, 1])
    nodes = [
        helper.make_node("Cast", ["image"], ["x"], to=TensorProto.FLOAT),
        helper.make_node("ReduceMean", ["x"], ["m"], axes=[1, 2, 3], keepdims=0),
        helper.make_node("Mul", ["m", "a"], ["am"]),
        helper.make_node("Add", ["am", "b"], ["s"]),
        helper.make_node("Unsqueeze", ["s", "one"], ["angle"]),
    ]
    inits = [
        helper.make_tensor("a", TensorProto.FLOAT, [], [a]),
        helper.make_tensor("b", TensorProto.FLOAT, [], [b]),
        helper.make_tensor("one", TensorProto.INT64, [1], [1]),
    ]
    graph = helper.make_graph(nodes, "affine_of_mean", [x], [y], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    path.with_suffix(".json").write_text(json.dumps(sidecar or SIDECAR))
    return path


def constant_frames(values) -> np.ndarray:
    return np.stack([np.full((4, 6, 3), v, dtype=np.uint8) for v in values])


MEMBERS = [(0.5, -0.125), (0.25, 0.0), (-0.125, 0.5)]  # powers of two: exact in float32


def _ensemble(folder):
    folder.mkdir()
    for k, (a, b) in enumerate(MEMBERS):
        affine_of_mean(folder / f"net_{k}.onnx", a, b)
    return folder


def test_foreign_ensemble_scores_exactly_the_variance_of_its_members(tmp_path):
    folder = _ensemble(tmp_path / "foreign")
    scorer = parse_scorer_spec(f"deep_ensemble:model={folder}").build()
    values = [0, 1, 2, 10, 255]
    [result] = scorer.score(constant_frames(values)).values()
    predictions = np.array([[a * v + b for a, b in MEMBERS] for v in values])
    assert result.variance.tolist() == np.var(predictions, axis=1).tolist()
    assert result.mean.tolist() == predictions.mean(axis=1).tolist()
    assert result.n_samples == 3
    ddof1 = parse_scorer_spec(f"deep_ensemble:model={folder},ddof=1").build()
    [unbiased] = ddof1.score(constant_frames(values)).values()
    assert unbiased.score.tolist() == np.var(predictions, axis=1, ddof=1).tolist()
    spec = parse_scorer_spec(f"deep_ensemble:model={folder}")
    assert spec.label == "de3"
    assert sorted(p.name for p in spec.model_paths()) == sorted(
        [f"net_{k}.onnx" for k in range(3)] + [f"net_{k}.json" for k in range(3)]
    )


def test_fixed_batch_and_uint8_inputs(tmp_path):
    path = affine_of_mean(tmp_path / "m.onnx", 1.0, 0.0, batch=1, dtype=TensorProto.UINT8)
    model = OnnxSteeringModel(path)
    assert model.predict(constant_frames([3, 7, 9])).tolist() == [3.0, 7.0, 9.0]


def test_preprocessing_follows_the_sidecar():
    frame = np.arange(6 * 2 * 3, dtype=np.uint8).reshape(6, 2, 3)  # 6 rows, 2 columns
    spec = InputSpec(layout="NCHW", height=3, width=2, colour="BGR", scale="divide by 255",
                     crop=(2, 1))  # fmt: skip
    x = spec.prepare(frame[None])
    expected = frame[2:5, :, ::-1].astype(np.float32) / np.float32(255)
    assert x.shape == (1, 3, 3, 2)
    np.testing.assert_allclose(x[0], expected.transpose(2, 0, 1), rtol=1e-7)
    scaled = InputSpec(layout="NHWC", height=3, width=2, crop=(4, 2), crop_of_height=12)
    assert scaled.rows(6) == (2, 5)  # the rows of a 12-row frame, halved


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ({"layout": "CHW"}, "input.layout is 'CHW'; expected one of 'NHWC', 'NCHW'"),
        ({"colour": "HSV"}, "input.colour is 'HSV'"),
        ({"crop": [1]}, "input.crop must be null or [top, bottom]"),
        ({"size": 3}, "unknown keys ['size']"),
    ],
)
def test_a_bad_sidecar_names_its_key(tmp_path, change, says):
    sidecar = {"input": {**SIDECAR["input"], **change}, "output": "steering"}
    path = affine_of_mean(tmp_path / "m.onnx", 1.0, 0.0, sidecar=sidecar)
    with pytest.raises(ModelError, match=r"m\.json") as error:
        OnnxSteeringModel(path)
    assert says in str(error.value)


def test_a_model_without_sidecar_says_what_to_write(tmp_path):
    path = affine_of_mean(tmp_path / "m.onnx", 1.0, 0.0)
    path.with_suffix(".json").unlink()
    with pytest.raises(ModelError, match=r"no sidecar m\.json beside it"):
        Sidecar.read(path)


def test_simulate_drives_with_an_onnx_model(tmp_path):
    sidecar = {**SIDECAR, "input": {**SIDECAR["input"], "height": 4, "width": 6}}
    model = affine_of_mean(tmp_path / "steady.onnx", 0.0, 0.0625, sidecar=sidecar)
    out = tmp_path / "run.mcap"
    result = runner.invoke(
        app, ["simulate", "--driver", str(model), "--duration", "1", "--out", str(out), "-q"]
    )
    assert result.exit_code == 0, result.output
    table = read_frame_table(out)
    assert table.simulation.driving_model == "steady"
    assert table.simulation.driving_model_sha256 == OnnxDriver(model).sha256
    assert table.n_frames == 20
    assert table.df["steering"].to_list() == pytest.approx([0.0625] * 20)


def test_export_equals_torch_to_1e5(tmp_path):
    torch.manual_seed(3)
    folder = tmp_path / "de2"
    for k in range(2):
        save_checkpoint(Dave2(), folder / f"member_0{k}", {"architecture": "dave2", "config": {}})
    out = tmp_path / "onnx"
    result = runner.invoke(app, ["export", "onnx", str(folder), "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "member_00.json", "member_00.onnx", "member_01.json", "member_01.onnx",
    ]  # fmt: skip
    frames = np.random.default_rng(1).integers(0, 256, (6, 120, 160, 3), dtype=np.uint8)
    [torch_scores] = (
        parse_scorer_spec(f"deep_ensemble:model={folder}").build().score(frames).values()
    )
    [onnx_scores] = parse_scorer_spec(f"deep_ensemble:model={out}").build().score(frames).values()
    np.testing.assert_allclose(onnx_scores.score, torch_scores.score, atol=1e-5, rtol=0)
    np.testing.assert_allclose(onnx_scores.mean, torch_scores.mean, atol=1e-5, rtol=0)
    again = runner.invoke(app, ["export", "onnx", str(folder), "--out", str(out), "-q"])
    assert again.exit_code == 2 and "--force" in again.output
    into_itself = runner.invoke(app, ["export", "onnx", str(folder), "--out", str(folder), "-q"])
    assert into_itself.exit_code == 2 and (folder / "member_00.json").read_text().startswith("{")
    forced = runner.invoke(
        app, ["export", "onnx", str(folder), "--out", str(folder), "--force", "-q"]
    )
    assert forced.exit_code == 2 and "writing there would destroy it" in forced.output
    assert "architecture" in json.loads((folder / "member_00.json").read_text())


def test_onnxruntime_threads_follow_torch(tmp_path, monkeypatch):
    from workbench.threads import torch_threads

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    model = OnnxSteeringModel(affine_of_mean(tmp_path / "m.onnx", 1.0, 0.0))
    for threads in (1, 2, 1):
        with torch_threads(threads):
            assert model.predict(constant_frames([5])).tolist() == [5.0]
            options = model._session.get_session_options()
            assert options.intra_op_num_threads == threads
            assert options.get_session_config_entry("session.intra_op.allow_spinning") == "0"
