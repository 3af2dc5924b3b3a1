"""Reference trajectories: derivatives consistent, Cartesian paths followed, joints chosen."""

import numpy as np
import pytest

from afismc.sim import references


@pytest.mark.parametrize("cfg", [
    references.RampRef(rate_rad_s=(0.1, -0.2, 0.3)),
    references.SineRef(amplitude_rad=(0.3,), frequency_hz=(0.5, 1.0, 0.25), phase_rad=(0.1,)),
    references.QuinticRef(q1_rad=(0.5, -0.4, 0.2), move_time_s=1.5, start_time_s=0.2),
    references.LineRef(),
    references.CircleRef(),
])
def test_reference_derivatives_are_consistent(cfg):
    t = np.linspace(0, 2.0, 4001)
    q, dq, ddq = references.sample(cfg, t, 3)
    h = t[1] - t[0]
    assert np.abs(np.gradient(q, h, axis=0)[2:-2] - dq[2:-2]).max() < 1e-4
    assert np.abs(np.gradient(dq, h, axis=0)[2:-2] - ddq[2:-2]).max() < 1e-2 * max(1, np.abs(ddq).max())


def test_cartesian_reference_follows_path():
    from afismc.robots import planar3 as kinematics
    cfg = references.CircleRef()
    t = np.linspace(0, 4, 200)
    q, _, _ = references.sample(cfg, t, 3)
    p = kinematics.forward(q)[:, :2]
    assert np.allclose(np.linalg.norm(p - np.array(cfg.center_m), axis=1), cfg.radius_m, atol=1e-12)


def test_reference_only_moves_chosen_joints():
    q, dq, _ = references.sample(references.RampRef(joints=(2,), q0_rad=(0.1,), rate_rad_s=(1.0,)),
                                 np.array([0.0, 1.0]), 3)
    assert np.allclose(q[1], [0.1, 1.1, 0.1]) and np.allclose(dq[1], [0, 1, 0])
