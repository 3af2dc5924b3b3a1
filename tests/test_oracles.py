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
def test_controllers_call_gives_the_beliefs_terms(name):
    """terms_into (the controllers' call) assembles the same M and N as the public methods."""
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


def _cases():
    from afismc.experiment import case_from_dict
    puma = {"model": "puma560", "weld": ["j1", "j2", "j3"], "weld_rad": [0.0, -0.7854, 1.5708]}
    noisy = {"param_delta": 0.2, "input_gain_error": -0.2, "noise_q_rad": 1e-5, "noise_dq_rad_s": 1e-4,
             "disturbance": "sine", "disturbance_nm": [1.0]}
    raw = [
        {"name": "afismc", "controller": "afismc"},
        {"name": "ismc-sign", "controller": "ismc", "controller_params": {"switching": "sign"}},
        {"name": "afismc-printed-noisy", "controller": "afismc", "belief": "as_printed", "uncertainty": noisy},
        {"name": "ismc-step", "controller": "ismc", "reference": {"kind": "step", "height_rad": [0.3]}},
        {"name": "puma", "controller": "afismc", "belief": "nominal", "plant": puma,
         "reference": {"kind": "sine", "amplitude_rad": [0.5, 0.4, 0.6]}, "controller_params": {"gamma_nm": [2.0]}},
        {"name": "puma-wrist-welded", "controller": "ismc", "belief": "no_friction",
         "plant": {"model": "puma560", "weld": ["j4", "j5", "j6"], "weld_rad": [0.0, 0.0, 0.0]},
         "reference": {"kind": "quintic", "q0_rad": [0.0, -0.78, 1.57], "q1_rad": [0.5, -0.5, 1.2], "move_time_s": 0.5}},
    ]
    return [case_from_dict({}, dict(r, duration_s=0.7)) for r in raw]


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c.name)
def test_compiled_loop_equals_python_loop_bit_for_bit(case):
    from afismc import fastloop
    from afismc.experiment import run_case

    assert fastloop.AVAILABLE
    a = run_case(case, compiled=True, flush_every=128)
    b = run_case(case, compiled=False, flush_every=128)
    assert a.ok and b.ok
    for k in b.signals:
        assert np.array_equal(a.signals[k], b.signals[k], equal_nan=True), k
    assert a.metrics == b.metrics


def test_compiled_loop_diverges_where_the_python_loop_does():
    import dataclasses

    from afismc.experiment import run_case

    case = _cases()[3]                                  # a 0.3 rad step: the joints speed up, then slow
    case = dataclasses.replace(case, plant=dataclasses.replace(case.plant, max_joint_speed_rad_s=5.0))
    a = run_case(case, compiled=True)
    b = run_case(case, compiled=False)
    assert not a.ok and a.error == b.error and "beyond the bound" in a.error
    assert len(a.t_s) == len(b.t_s) > 10
    assert np.array_equal(a.signals["q_rad"], b.signals["q_rad"])


def test_other_controllers_take_the_python_loop():
    from afismc import fastloop
    from afismc.experiment import build_case, case_from_dict

    case = case_from_dict({}, {"name": "p", "controller": "pid", "duration_s": 0.1})
    plant, ctrl, t, ref, rng = build_case(case)
    assert fastloop.plan(plant, ctrl, case, None, None, None, ref, (), None, 1.0) is None
