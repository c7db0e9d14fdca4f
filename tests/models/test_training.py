"""Training on arrays and on a tiny synthetic MCAP log; the pipeline's checkpoints and cards."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tests.models.road_logs import road_frame, write_road_log
from workbench.errors import ConfigError, LogFormatError
from workbench.io.atomic import sha256_file
from workbench.models.augmentation import AugmentConfig
from workbench.models.checkpoints import ensemble_members, load_checkpoint
from workbench.models.dave2 import Dave2
from workbench.models.preprocessing import crop_resize, small_batch_to_tensor
from workbench.models.training import (
    TrainConfig,
    evaluate_loss,
    split_indices,
    swap_labels,
    train_dave2,
)
from workbench.pipeline.train import Dave2TrainOptions, load_training_data, train_dave2_models

NO_AUGMENT = AugmentConfig(probability=0.0)


def _data(n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    steering = np.random.default_rng(seed).uniform(-0.6, 0.6, n).astype(np.float32)
    return np.stack([crop_resize(road_frame(s)) for s in steering]), steering


def test_split_is_seeded_disjoint_and_eighty_twenty():
    train, val = split_indices(100, 0.2, seed=3)
    assert len(train) == 80 and len(val) == 20 and not set(train) & set(val)
    again, _ = split_indices(100, 0.2, seed=3)
    assert np.array_equal(train, again)
    with pytest.raises(ConfigError):
        split_indices(1, 0.2, 0)


def test_swap_labels_permutes_only_the_chosen_fraction():
    labels = np.arange(10, dtype=np.float32)
    swapped = swap_labels(labels, 0.5, np.random.default_rng(0))
    assert sorted(swapped) == sorted(labels)
    assert (swapped != labels).sum() <= 5


def test_a_few_steps_lower_the_loss():
    images, steering = _data()
    torch.manual_seed(0)
    before = evaluate_loss(
        Dave2(), small_batch_to_tensor(images), torch.from_numpy(steering), "mse"
    )
    config = TrainConfig(
        epochs=6,
        batch_size=16,
        learning_rate=1e-3,
        augment=NO_AUGMENT,
        early_stopping=False,
        seed=0,
    )
    result = train_dave2(images, steering, config)
    after = evaluate_loss(
        result.model, small_batch_to_tensor(images), torch.from_numpy(steering), "mse"
    )
    assert after < 0.5 * before
    assert len(result.history) == 6 and result.best_val_loss == min(
        r.val_loss for r in result.history
    )
    assert result.n_train == 32 and result.n_val == 8


def test_early_stopping_stops_after_patience_epochs_without_improvement():
    images, steering = _data(20)
    # lr 0: the validation loss never moves, so only epoch 1 "improves"
    config = TrainConfig(
        epochs=20, batch_size=8, patience=2, augment=NO_AUGMENT, max_steps_per_epoch=1
    )
    config = TrainConfig(**{**config.__dict__, "learning_rate": 1e-12})
    result = train_dave2(images, steering, config)
    assert result.stopped_early and len(result.history) == 3 and result.best_epoch == 1


def test_same_seed_same_model_other_seed_other_model():
    images, steering = _data(24)
    config = TrainConfig(epochs=1, batch_size=8, max_steps_per_epoch=2)
    a = train_dave2(images, steering, config).model
    b = train_dave2(images, steering, config).model
    c = train_dave2(images, steering, TrainConfig(**{**config.__dict__, "seed": 1})).model
    assert torch.equal(a.fc4.weight, b.fc4.weight)
    assert not torch.equal(a.fc4.weight, c.fc4.weight)


def test_bad_inputs_are_reported():
    images, steering = _data(4)
    with pytest.raises(ConfigError, match="crops"):
        train_dave2(images[..., 0], steering, TrainConfig())
    with pytest.raises(ConfigError, match="labels"):
        train_dave2(images, steering[:3], TrainConfig())
    with pytest.raises(ConfigError, match="loss"):
        TrainConfig(loss="huber")


def test_training_data_from_a_log(tmp_path):
    log = write_road_log(tmp_path / "road.mcap", n_frames=30)
    data = load_training_data([log], every=2)
    assert data.images.shape == (15, 80, 160, 3) and data.steering.shape == (15,)
    assert data.sources[0]["frames"] == 15 and len(data.sources[0]["sha256"]) == 64
    # the crop of frame 0 is the crop of the frame drawn for its label (up to JPEG noise)
    expected = crop_resize(road_frame(float(data.steering[0]))).astype(int)
    assert np.abs(data.images[0].astype(int) - expected).mean() < 4


def test_a_log_without_steering_is_an_error(tmp_path):
    from tests.factories import make_simulation, write_log

    path = write_log(
        tmp_path / "s.mcap", make_simulation(n_frames=5, onsets=[0], off_track_frames=5)
    )
    with pytest.raises(LogFormatError, match="no usable training frame"):
        load_training_data([path])


def test_pipeline_writes_an_ensemble_with_cards(tmp_path):
    log = write_road_log(tmp_path / "road.mcap", n_frames=24)
    config = TrainConfig(epochs=1, batch_size=8, max_steps_per_epoch=1)
    result = train_dave2_models(
        [log], tmp_path / "de2", Dave2TrainOptions(members=2, seed=5), config, quiet=True
    )
    members = ensemble_members(tmp_path / "de2")
    assert [m.name for m in members] == ["member_00.safetensors", "member_01.safetensors"]
    cards = [load_checkpoint(m, expect="dave2")[1] for m in members]
    assert [c["seed"] for c in cards] == [5, 6]
    assert cards[0]["data"] == [{"log": "road.mcap", "sha256": sha256_file(log), "frames": 24}]
    assert cards[0]["val_loss"] == pytest.approx(result.val_losses[0])
    assert cards[0]["preprocessing"]["resize"] == [80, 160]
    summary = json.loads((tmp_path / "de2" / "ensemble.json").read_text())
    assert summary["seeds"] == [5, 6] and summary["members"] == [
        "member_00.safetensors",
        "member_01.safetensors",
    ]
