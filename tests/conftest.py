import numpy as np
import pytest

from afismc.sim.plant import Plant, PlantOptions


@pytest.fixture
def plant():
    return Plant(PlantOptions(), control_period_s=0.001)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_states(rng, n, speed_rad_s=2.0):
    q = rng.uniform(-np.pi, np.pi, (n, 3))
    dq = rng.uniform(-speed_rad_s, speed_rad_s, (n, 3))
    return q, dq
