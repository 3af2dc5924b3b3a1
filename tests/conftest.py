import numpy as np
import pytest

from afismc.sim.plant import Plant, PlantOptions


@pytest.fixture
def plant():
    return Plant(PlantOptions(), control_period_s=0.001)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
