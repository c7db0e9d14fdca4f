from __future__ import annotations

import pytest

from tests.factories import make_simulation, write_log
from tests.scoring.scoring_factories import tiny_specs, write_models


@pytest.fixture(scope="session")
def models(tmp_path_factory):
    return write_models(tmp_path_factory.mktemp("models"))


@pytest.fixture(scope="session")
def specs(models):
    return tiny_specs(models)


@pytest.fixture
def tiny_log(tmp_path):
    return write_log(
        tmp_path / "in" / "sim.mcap", make_simulation(n_frames=10, image_shape=(40, 80), name="sim")
    )
