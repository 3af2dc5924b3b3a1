"""The compiled hot path equals its readable oracles: fuzzy kernel, beliefs, the ISMC/AFISMC law."""

import numpy as np
import pytest

from afismc import fuzzy
from afismc.beliefs import make_belief
from afismc.controllers import Context, make_controller

LIMIT = np.full(3, 50.0)


@pytest.mark.parametrize("system", [fuzzy.fis1(), fuzzy.fis2(),
                                    fuzzy.fis2(fuzzy.Universe(-2.0, 3.0, 61), fuzzy.Universe(-1.0, 1.0, 21),
                                               fuzzy.Universe(0.0, 1.0, 41), fuzzy.Universe(-1.0, 1.0, 81))],
                         ids=["fis1", "fis2", "fis2_odd_steps"])
def test_kernel_equals_point_by_point_reference(system):
    """The few-point integration gives scikit-fuzzy's area and moment (the numpy transcription)."""
    rng = np.random.default_rng(11)
    lo, hi = system.input_universes[0].lo, system.input_universes[0].hi
    X = rng.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo), (4000, system.n_inputs))
    X[:50] = 0.0
    X[50:100] = fuzzy.triangle_vertices(system.input_universes[0], len(system.input_sets[0]))[
        rng.integers(0, len(system.input_sets[0]), (50, system.n_inputs)), 1]
    fast = np.stack(system(*X.T), -1)
    ref = np.stack(system.reference(*X.T), -1)
    assert np.abs(fast - ref).max() <= 1e-13 * max(1.0, abs(hi))


def test_parallel_kernel_equals_serial():
    system = fuzzy.fis2()
    rng = np.random.default_rng(2)
    e, de = rng.uniform(-0.012, 0.012, (2, fuzzy._PARALLEL_MIN * 3 + 7))
    big = np.stack(system(e, de), -1)                      # parallel path
    one = np.array([np.stack(system(e[i:i + 1], de[i:i + 1]), -1)[0] for i in range(0, len(e), 97)])
    assert np.array_equal(big[::97], one)


@pytest.mark.parametrize("name", ["corrected", "as_printed"])
def test_compiled_belief_terms_equal_numpy(name):
    b = make_belief("planar3", name)
    rng = np.random.default_rng(5)
    q, dq = rng.uniform(-4, 4, (2, 300, 3))
    M, N = np.empty((300, 3, 3)), np.empty((300, 3))
    b.terms_into(q, dq, M, N)
    assert np.abs(M - b.mass_matrix(q)).max() <= 1e-14
    assert np.abs(N - b.bias(q, dq)).max() <= 1e-12


@pytest.mark.parametrize("belief", ["corrected", "as_printed"])
@pytest.mark.parametrize("name, params", [
    ("ismc", {}), ("ismc", {"switching": "sign"}), ("afismc", {}),
    ("afismc", {"fuzzy_gains": False}), ("afismc", {"fuzzy_switching": False}),
    ("afismc", {"switching": "sign", "fuzzy_switching": False, "spread_kp": 0.9}),
], ids=["ismc", "ismc-sign", "afismc", "afismc-no-gains", "afismc-sat", "afismc-sign-spread"])
@pytest.mark.parametrize("batch", [1, 100])                 # 100 takes the parallel path
def test_compiled_law_equals_numpy_law(name, params, belief, batch):
    ctx = Context(make_belief("planar3", belief), 3, 0.001, LIMIT)
    fast, slow = make_controller(name, params, ctx), make_controller(name, params, ctx)
    fast.reset(batch)
    slow.reset(batch)
    rng = np.random.default_rng(1)
    for _ in range(30):
        q, dq = rng.normal(0, 1, (2, batch, 3))
        qd = q - rng.normal(0, 0.01, (batch, 3))
        dqd = dq - rng.normal(0, 0.1, (batch, 3))
        ddqd = rng.normal(0, 1, (batch, 3))
        a = fast(q, dq, qd, dqd, ddqd)
        b = slow.law_numpy(q, dq, qd, dqd, ddqd)
        assert np.abs(a - b).max() <= 1e-12
        for s in fast.SIGNALS:
            assert np.abs(fast.signals[s] - slow.signals[s]).max() <= 1e-12, s
    assert fast.ticks == slow.ticks == 30
