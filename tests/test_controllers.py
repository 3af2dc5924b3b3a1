"""One battery over every registered controller and belief; oracles for the laws."""

import numpy as np
import pytest

from afismc.controllers import REGISTRY, Context, make_controller
from afismc.controllers.afismc import AFISMCConfig
from afismc.robots import Planar3Corrected, make_belief
from afismc.sim.plant import Plant, PlantOptions

LIMIT = np.array([50.0, 50.0, 50.0])


def ctx(belief="corrected"):
    return Context(make_belief("planar3", belief), 3, 0.001, LIMIT)


def inputs(rng, batch, scale=1.0):
    q = rng.uniform(-np.pi, np.pi, (batch, 3))
    dq = rng.uniform(-2, 2, (batch, 3)) * scale
    qd = q + rng.normal(0, 0.05 * scale, (batch, 3))
    return q, dq, qd, rng.normal(0, 0.5, (batch, 3)), rng.normal(0, 2, (batch, 3))


def rollout(c, batch, ticks=40, scale=1.0, seed=0):
    rng = np.random.default_rng(seed)
    c.reset(batch)
    return np.array([c(*inputs(rng, batch, scale)) for _ in range(ticks)])


@pytest.mark.parametrize("belief", ["corrected", "as_printed"])
@pytest.mark.parametrize("name", sorted(REGISTRY))
class TestBattery:
    def test_finite_and_shaped(self, name, belief):
        c = make_controller(name, {}, ctx(belief))
        for batch in (1, 5):
            out = rollout(c, batch)
            assert out.shape == (40, batch, 3)
            assert np.all(np.isfinite(out))
            for k in c.SIGNALS:
                assert c.signals[k].shape == (batch, 3) and np.all(np.isfinite(c.signals[k]))

    def test_respects_torque_limits(self, name, belief):
        c = make_controller(name, {}, ctx(belief))
        out = rollout(c, 8, scale=50.0)            # huge errors: the law asks for far more
        assert np.abs(out).max() <= 50.0
        assert np.isclose(np.abs(out).max(), 50.0)

    def test_deterministic_and_reset(self, name, belief):
        c = make_controller(name, {}, ctx(belief))
        a = rollout(c, 3)
        b = rollout(c, 3)                           # rollout() resets first
        assert a.tobytes() == b.tobytes()
        c2 = make_controller(name, {}, ctx(belief))
        assert rollout(c2, 3).tobytes() == a.tobytes()

    def test_batch_rows_equal_single_runs(self, name, belief):
        c = make_controller(name, {}, ctx(belief))
        rng = np.random.default_rng(1)
        seq = [inputs(rng, 4) for _ in range(20)]
        c.reset(4)
        batch = np.array([c(*x) for x in seq])
        for i in range(4):
            c.reset(1)
            single = np.array([c(*(a[i:i + 1] for a in x)) for x in seq])
            assert np.abs(single[:, 0] - batch[:, i]).max() <= 1e-12

    def test_rejects_wrong_shape(self, name, belief):
        c = make_controller(name, {}, ctx(belief))
        with pytest.raises(ValueError, match="shape"):
            c(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_unknown_controller_lists_known():
    with pytest.raises(ValueError, match="known: afismc, ctc, fo_fuzzy_pid, fopid, fuzzy_pid, ismc, pid, smc"):
        make_controller("lqr", {}, ctx())


def test_unknown_gain_key_is_an_error():
    with pytest.raises(ValueError, match="unknown key 'controller_params.kp'"):
        make_controller("ismc", {"kp": 3.0}, ctx())


def test_ismc_sliding_variable_starts_at_zero():
    c = make_controller("ismc", {}, ctx())
    rng = np.random.default_rng(2)
    c.reset(6)
    c(*inputs(rng, 6))
    assert np.abs(c.signals["s"]).max() == 0.0


def test_afismc_without_fuzzy_is_ismc():
    base = {"gamma_nm": 15.0, "phi_rad_s": 0.2, "kp_per_s": 30.0, "ki_per_s2": 200.0}
    a = make_controller("afismc", AFISMCConfig(**{k: (v,) for k, v in base.items()},
                                                fuzzy_switching=False, fuzzy_gains=False), ctx())
    i = make_controller("ismc", base, ctx())
    assert rollout(a, 3).tobytes() == rollout(i, 3).tobytes()


def test_afismc_gains_are_base_at_zero_error():
    c = make_controller("afismc", {"gain_filter": "none"}, ctx())
    kp, ki = c.gains(np.zeros((1, 3)), np.zeros((1, 3)))
    assert np.allclose(kp, 40.0, atol=1e-12) and np.allclose(ki, 400.0, atol=1e-12)
    kp2, ki2 = c.gains(np.full((1, 3), 1.0), np.full((1, 3), 1.0))     # |e| PB and growing -> Kp PB, Ki Z
    assert np.all(kp2 > 40.0 * 1.3) and np.all(ki2 < 400.0 * 0.7)


def test_the_magnitude_reading_is_the_same_for_either_sign_of_the_error():
    c = make_controller("afismc", {"gain_filter": "none", "fis2_sign": "magnitude"}, ctx())
    rng = np.random.default_rng(4)
    e, de = rng.normal(0, 0.01, (1, 3)), rng.normal(0, 0.1, (1, 3))
    a, b = c.gains(e, de), c.gains(-e, -de)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    p = make_controller("afismc", {"gain_filter": "none", "fis2_sign": "project"}, ctx())
    assert not np.allclose(p.gains(e, de)[0], p.gains(-e, -de)[0])     # the printed tables are not


def test_the_gain_filter_has_the_loop_time_constant():
    """tau = 1/sqrt(Ki_base) = 50 ms: after tau the filtered gain has moved 1 - 1/e of a step."""
    c = make_controller("afismc", {}, ctx())
    raw = make_controller("afismc", {"gain_filter": "none"}, ctx())
    e, de = np.full((1, 3), 1.0), np.full((1, 3), 1.0)
    target = raw.gains(e, de)[0]
    c.reset(1)
    for _ in range(50):                                 # 50 ticks of 1 ms
        kp, _ = c.gains(e, de)
        c.ticks += 1
    moved = (kp - 40.0) / (target - 40.0)
    assert np.allclose(moved, 1 - np.exp(-1), atol=0.01)


def _closed_loop(name, params, q0_err, ticks=1500, dt=0.001):
    plant = Plant(PlantOptions(), dt)
    c = make_controller(name, params, Context(Planar3Corrected(), 3, dt, plant.torque_limit_nm))
    qd = np.array([0.2, 0.4, -0.3])
    plant.reset(qd + q0_err)
    c.reset(1)
    z = np.zeros((1, 3))
    e = []
    for _ in range(ticks):
        q = plant.joint_angles()
        e.append(q - qd)
        plant.step(c(q[None], plant.joint_velocities()[None], qd[None], z, z)[0])
    return np.array(e)


def test_ctc_oracle_second_order_error_dynamics():
    """Exact model => e'' + Kd e' + Kp e = 0; with Kp = w^2, Kd = 2w: e(t) = e0 (1 + w t) exp(-w t)."""
    w = 10.0
    e0 = np.array([0.05, -0.03, 0.02])
    e = _closed_loop("ctc", {"kp_per_s2": w * w, "kd_per_s": 2 * w}, e0)
    t = np.arange(len(e)) * 0.001
    analytic = e0 * ((1 + w * t) * np.exp(-w * t))[:, None]
    assert np.abs(e - analytic).max() < 2e-4 * np.abs(e0).max() * 10   # ZOH at 1 ms: ~1e-5 rad
    assert np.abs(e - analytic).max() < 1e-4


def test_pid_gravity_compensation_holds_pose():
    e = _closed_loop("pid", {"ki_nm_per_rad_s": 0.0}, np.zeros(3), ticks=500)
    assert np.abs(e).max() < 1e-9
