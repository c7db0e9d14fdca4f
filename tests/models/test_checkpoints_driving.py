"""Checkpoint round trips and closed-loop drivers built from checkpoints."""

from __future__ import annotations

import hashlib
import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from tests.models.road_logs import road_frame
from workbench.errors import ModelError
from workbench.models.checkpoints import (
    checkpoint_sha256,
    ensemble_members,
    load_checkpoint,
    save_checkpoint,
)
from workbench.models.dave2 import Dave2, Dave2Config
from workbench.models.driving import load_driver
from workbench.models.preprocessing import preprocess_batch


def _save(path, seed=0, **config):
    torch.manual_seed(seed)
    model = Dave2(Dave2Config(**config))
    card = {
        "architecture": "dave2",
        "config": model.config.to_dict(),
        "val_loss": 0.01,
        "seed": seed,
    }
    return model, save_checkpoint(model, path, card)


def test_round_trip_keeps_weights_config_and_card(tmp_path):
    model, path = _save(tmp_path / "m", dropout_rate=0.1, activation="elu")
    assert path.name == "m.safetensors" and (tmp_path / "m.json").exists()
    loaded, card = load_checkpoint(path, expect="dave2")
    assert card["val_loss"] == 0.01 and loaded.config == model.config and not loaded.training
    for (name, a), (_, b) in zip(
        model.state_dict().items(), loaded.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name
    x = preprocess_batch(np.stack([road_frame(0.2)]))
    model.eval()
    with torch.no_grad():
        torch.testing.assert_close(model(x), loaded(x), rtol=0, atol=0)


def test_bad_checkpoints_are_model_errors(tmp_path):
    _, path = _save(tmp_path / "m")
    with pytest.raises(ModelError, match="expected a selforacle"):
        load_checkpoint(path, expect="selforacle")
    card = json.loads((tmp_path / "m.json").read_text())
    card["config"]["activation"] = "linear"
    (tmp_path / "m.json").write_text(json.dumps({**card, "architecture": "dave2"}))
    load_checkpoint(path)  # same tensors, other activation: still loads
    (tmp_path / "other.safetensors").write_bytes(b"junk")
    (tmp_path / "other.json").write_text(json.dumps(card))
    with pytest.raises(ModelError, match="unreadable"):
        load_checkpoint(tmp_path / "other.safetensors")
    with pytest.raises(ModelError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.safetensors")


def test_single_model_driver(tmp_path):
    model, path = _save(tmp_path / "m")
    driver = load_driver(path)
    assert driver.name == "m" and driver.sha256 == checkpoint_sha256(path)
    driver.reset(seed=3)
    frame = road_frame(-0.3)
    steering = driver.act(SimpleNamespace(image=frame))
    with torch.no_grad():
        expected = float(model.eval()(preprocess_batch(frame[None]))[0, 0])
    assert steering == pytest.approx(float(np.clip(expected, -1, 1)), abs=1e-6)


def test_ensemble_driver_steers_with_the_members_mean(tmp_path):
    folder = tmp_path / "de3"
    models = [_save(folder / f"member_{i:02d}", seed=i)[0].eval() for i in range(3)]
    driver = load_driver(folder)
    frames = np.stack([road_frame(0.1), road_frame(-0.4)])
    with torch.no_grad():
        each = torch.stack([m(preprocess_batch(frames))[:, 0] for m in models])
    np.testing.assert_allclose(driver.predict(frames), each.mean(0).clamp(-1, 1).numpy(), atol=1e-6)
    hashes = "\n".join(checkpoint_sha256(m) for m in ensemble_members(folder))
    assert driver.sha256 == hashlib.sha256(hashes.encode()).hexdigest()
    assert driver.name == "de3"


def test_mc_dropout_driver_is_deterministic_by_default_and_sampled_on_request(tmp_path):
    _, path = _save(tmp_path / "mcd", dropout_rate=0.3)
    frame = road_frame(0.0)[None]
    plain = load_driver(path)
    assert plain.predict(frame) == plain.predict(frame)
    sampled = load_driver(path, mc_samples=4)
    sampled.reset(seed=1)
    first = sampled.predict(frame)
    sampled.reset(seed=1)
    assert sampled.predict(frame) == first  # same seed, same masks
    assert sampled.predict(frame) != first  # fresh masks
    _, plain_path = _save(tmp_path / "plain")
    with pytest.raises(ModelError, match="needs a model with dropout"):
        load_driver(plain_path, mc_samples=4)


def test_missing_model_is_an_error(tmp_path):
    with pytest.raises(ModelError, match="no such model"):
        load_driver(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelError, match="without member"):
        load_driver(tmp_path / "empty")
