"""The MuJoCo plant: timing, variants, divergence, energy, determinism."""

import mujoco
import numpy as np
import pytest

from afismc.errors import ConfigError
from afismc.sim.plant import DivergenceError, Plant, PlantOptions


def test_model_file_is_as_specified(plant):
    m = plant.model
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == 0.001
    assert np.allclose(m.opt.gravity, [0, 0, -9.81])
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0) and np.all(m.dof_frictionloss == 0)
    assert np.allclose(plant.torque_limit_nm, 50.0)
    assert np.allclose(m.body_mass[plant.link_body_ids], 1.0)
    assert np.allclose(m.body_inertia[plant.link_body_ids][:, 1], 0.5)


def test_control_period_must_be_integer_multiple():
    with pytest.raises(ConfigError, match=r"control_period_s = 0\.0015 .*timestep_s = 0\.001"):
        Plant(PlantOptions(), control_period_s=0.0015)
    p = Plant(PlantOptions(), control_period_s=0.004)
    assert p.n_substeps == 4
    p.step(np.zeros(3))
    assert p.time_s == pytest.approx(0.004)


def test_step_returns_consistent_state(plant):
    plant.reset(np.array([0.3, -0.2, 0.4]))
    plant.step(np.array([1.0, 2.0, 3.0]))
    q = plant.joint_angles()
    tip = plant.tip_position()
    # recompute from scratch at the same state: accessors must not be one step stale
    fresh = Plant(PlantOptions(), 0.001)
    fresh.reset(q, plant.joint_velocities())
    assert np.allclose(tip, fresh.tip_position(), atol=0)
    assert np.allclose(plant.mass_matrix(), fresh.mass_matrix(), atol=0)
    assert np.allclose(plant.bias_forces(), fresh.bias_forces(), atol=0)


def test_variants_via_mjspec():
    opts = PlantOptions(mass_scale=(1.2, 1.0, 0.8), inertia_scale=(1.5,),
                        damping_nm_s_per_rad=(0.1, 0.2, 0.3), frictionloss_nm=(0.05,),
                        armature_kg_m2=(0.01,))
    p = Plant(opts, 0.001)
    m = p.model
    assert np.allclose(m.body_mass[p.link_body_ids], [1.2, 1.0, 0.8])
    assert np.allclose(m.body_inertia[p.link_body_ids][:, 1], 0.75)
    assert np.allclose(m.dof_damping, [0.1, 0.2, 0.3])
    assert np.allclose(m.dof_frictionloss, 0.05)
    assert np.allclose(m.dof_armature, 0.01)
    with pytest.raises(ConfigError, match="mass_scale"):
        Plant(PlantOptions(mass_scale=(1.0, 2.0)), 0.001)


def _passive_drift_j(integrator):
    p = Plant(PlantOptions(integrator=integrator), 0.001)
    p.reset(np.array([0.0, 0.3, -0.2]))
    e0 = p.energy_j()
    drift = 0.0
    for _ in range(5000):
        p.step(np.zeros(3))
        drift = max(drift, abs(p.energy_j() - e0))
    return drift, np.abs(p.joint_velocities()).max()


def test_passive_energy_drift_rk4():
    """No damping, RK4 at 1 ms, 5 s of free swinging from a horizontal start.

    Measured here: max |E(t) - E(0)| = 8.5e-12 J over 5 s while the kinetic energy swings up to
    8.5 J.  The bound 1e-9 J leaves a factor ~100 for platform differences; semi-implicit Euler
    at the same step drifts 9.7e-3 J, so the bound tells the integrators (and a non-conservative
    model error) apart.
    """
    drift, speed = _passive_drift_j("RK4")
    assert drift < 1e-9
    assert speed > 1.0          # the arm really moved: a no-op would pass the drift check
    euler_drift, _ = _passive_drift_j("Euler")
    assert euler_drift > 1e-6


def test_divergence_raises_instead_of_resetting():
    p = Plant(PlantOptions(max_joint_speed_rad_s=50.0), 0.001)
    p.reset(np.zeros(3))
    with pytest.raises(DivergenceError, match=r"at t = .* s, joint j\d") as info:
        for _ in range(10000):
            p.step(np.array([50.0, -50.0, 50.0]))
    assert info.value.time_s > 0
    assert p.time_s == pytest.approx(info.value.time_s)   # not reset to 0


def test_nan_torque_raises():
    p = Plant(PlantOptions(), 0.001)
    with pytest.raises(DivergenceError):
        p.step(np.array([np.nan, 0.0, 0.0]))


def test_bit_identical_repeat():
    def run():
        p = Plant(PlantOptions(frictionloss_nm=(0.1,)), 0.002)
        p.reset(np.array([0.1, 0.2, 0.3]))
        out = []
        for k in range(500):
            p.step(np.array([np.sin(k * 0.01), 1.0, -0.5]))
            out.append(np.concatenate([p.joint_angles(), p.joint_velocities()]))
        return np.array(out)
    a, b = run(), run()
    assert a.tobytes() == b.tobytes()
