"""Every mutation operator builds a mutant that differs from the original model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.models.road_logs import road_frame
from workbench.errors import ConfigError
from workbench.models.augmentation import AugmentConfig
from workbench.models.dave2 import Dave2Config
from workbench.models.mutants import EXAMPLES, OPERATORS, Mutant
from workbench.models.preprocessing import crop_resize, small_batch_to_tensor
from workbench.models.training import TrainConfig, train_dave2

BASE_TRAIN = TrainConfig(
    epochs=3,
    batch_size=8,
    learning_rate=1e-3,
    min_delta=0.0,
    max_steps_per_epoch=4,
    augment=AugmentConfig(probability=0.0),
)
BASE_MODEL = Dave2Config()


@pytest.fixture(scope="module")
def data():
    steering = np.random.default_rng(0).uniform(-0.6, 0.6, 40).astype(np.float32)
    return np.stack([crop_resize(road_frame(s)) for s in steering]), steering


@pytest.fixture(scope="module")
def original(data):
    return train_dave2(*data, BASE_TRAIN, BASE_MODEL)


def test_every_operator_has_an_example():
    assert set(EXAMPLES) == set(OPERATORS)


@pytest.mark.parametrize("operator", sorted(OPERATORS))
def test_every_operator_builds_and_differs_from_the_original(operator, data, original):
    mutant = Mutant.parse(f"{operator}:{EXAMPLES[operator]}")
    model_config, train_config = mutant.apply(BASE_MODEL, BASE_TRAIN)
    assert (model_config, train_config) != (BASE_MODEL, BASE_TRAIN)
    model = train_dave2(*data, train_config, model_config).model
    x = small_batch_to_tensor(data[0][:4])
    with torch.no_grad():
        assert not torch.allclose(model(x), original.model(x))
    assert model.config == model_config


def test_what_each_operator_changes():
    def apply(text):
        return Mutant.parse(text).apply(BASE_MODEL, BASE_TRAIN)

    assert apply("change_activation:elu")[0].activation == "elu"
    assert apply("change_dropout:0.3")[0].dropout_rate == 0.3
    assert apply("change_label:0.25")[1].label_noise == 0.25
    assert apply("change_loss:mae")[1].loss == "mae"
    assert apply("add_regularisation:l2")[1].l2 == 0.01
    assert apply("add_regularisation:l1=0.001")[1].l1 == 0.001
    both = apply("add_regularisation:l1_l2")[1]
    assert both.l1 == both.l2 == 0.01
    assert apply("reduce_training:0.3")[1].data_fraction == 0.3
    epochs = apply("change_epochs:3")[1]
    assert epochs.epochs == 3 and not epochs.early_stopping


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("nonsense", "expected OP:PARAM"),
        ("flip_weights:1", "unknown mutation operator"),
        ("change_activation:relu", "already uses"),
        ("change_activation:swish", "unknown activation"),
        ("change_dropout:1.5", "between 0 and 1"),
        ("change_loss:huber", "unknown loss"),
        ("add_regularisation:l3", "l1, l2 or l1_l2"),
        ("change_epochs:0", "at least 1"),
        ("reduce_training:x", "expected a number"),
    ],
)
def test_bad_mutants_say_what_is_expected(text, message):
    with pytest.raises(ConfigError, match=message):
        Mutant.parse(text).apply(BASE_MODEL, BASE_TRAIN)


def test_names():
    mutant = Mutant.parse("add_regularisation:l2=0.001")
    assert str(mutant) == "add_regularisation:l2=0.001"
    assert mutant.name == "add_regularisation-l2-0.001"


def test_the_original_improves_after_its_first_epoch(original):
    # what makes change_epochs:1 differ from the original: its best epoch is a later one
    assert original.best_epoch > 1
