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
    references.ChirpRef(amplitude_rad=(0.2, 0.1, 0.15), f0_hz=(0.1,), f1_hz=(1.5, 1.0, 0.5), sweep_time_s=2.5),
    references.LemniscateRef(half_width_m=0.05, period_s=3.0, start_angle_rad=0.4),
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


def test_the_chirp_is_its_closed_form_and_holds_f1_after_the_sweep():
    cfg = references.ChirpRef(q0_rad=(0.1,), amplitude_rad=(0.2,), f0_hz=(0.2,), f1_hz=(1.0,), sweep_time_s=2.0)
    t = np.array([0.0, 1.0, 2.0, 3.0])
    q, dq, _ = references.sample(cfg, t, 1)
    theta = 2 * np.pi * np.array([0.0, 0.2 + 0.2, 0.4 + 0.8, 1.2 + 1.0])   # f0 t + k t^2 / 2, then + f1 (t - T)
    assert np.allclose(q[:, 0], 0.1 + 0.2 * np.sin(theta), atol=1e-12)
    assert np.allclose(dq[:, 0], 0.2 * 2 * np.pi * np.array([0.2, 0.6, 1.0, 1.0]) * np.cos(theta), atol=1e-12)


def test_the_lemniscate_is_a_figure_eight_through_its_centre():
    from afismc.robots import planar3 as kinematics
    cfg = references.LemniscateRef(center_m=(0.3, 0.1), half_width_m=0.06, period_s=2.0)
    t = np.linspace(0, 2.0, 401)
    q, _, _ = references.sample(cfg, t, 3)
    p = kinematics.forward(q)[:, :2] - np.array(cfg.center_m)
    a = cfg.half_width_m
    # Gerono: y^2 = x^2 (a^2 - x^2) / a^2 scaled by 1/4 from (a/2) sin 2th = a sin th cos th
    assert np.allclose(p[:, 1] ** 2, p[:, 0] ** 2 * (a**2 - p[:, 0] ** 2) / a**2, atol=1e-12)
    assert np.allclose(p[[0, 200, 400]], 0.0, atol=1e-12)          # it crosses the centre twice a period
    assert p[:, 0].max() == pytest.approx(a, rel=1e-4)


def test_a_square_disturbance_is_the_sign_of_the_sine():
    from afismc.sim import uncertainty

    unc = uncertainty.UncertaintyConfig(disturbance="square", disturbance_nm=(2.0,), disturbance_hz=1.0)
    t = np.array([0.0, 0.25, 0.6, 0.9, 1.1])
    assert uncertainty.disturbance_wave(unc, t).tolist() == [1.0, 1.0, -1.0, -1.0, 1.0]
    assert np.allclose(uncertainty.disturbance_nm(unc, t, 2)[:, 1], [2.0, 2.0, -2.0, -2.0, 2.0])
