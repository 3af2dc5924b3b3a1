"""Forward/inverse kinematics and Jacobian of the planar arm against MuJoCo."""

import mujoco
import numpy as np
import pytest
from helpers import random_states

from afismc.robots import planar3 as kin


def site_xz(plant, q):
    plant.reset(q)
    p = plant.tip_position()
    return np.array([p[0], p[2]])


def test_forward_matches_tip_site(plant, rng):
    q, _ = random_states(rng, 200)
    ours = kin.forward(q)[:, :2]
    theirs = np.array([site_xz(plant, qi) for qi in q])
    assert np.abs(ours - theirs).max() < 1e-12


def test_jacobian_matches_mj_jacsite(plant, rng):
    q, _ = random_states(rng, 100)
    jacp = np.zeros((3, plant.model.nv))
    jacr = np.zeros((3, plant.model.nv))
    err = 0.0
    for qi in q:
        plant.reset(qi)
        plant._ensure("forward")
        mujoco.mj_jacSite(plant.model, plant.data, jacp, jacr, plant.site_id)
        # world (x, z, rotation about -y) are the thesis's (x, y, phi)
        mj = np.stack([jacp[0], jacp[2], -jacr[1]])
        err = max(err, np.abs(kin.jacobian(qi) - mj).max())
    assert err < 1e-12


def test_erratum_jacobian_a11_sign(rng):
    q, _ = random_states(rng, 100)
    printed = kin.jacobian_as_printed(q)
    true = kin.jacobian(q)
    diff = printed[:, 0, 0] - true[:, 0, 0]
    assert np.allclose(diff, 2 * 0.2 * np.sin(q[:, 0] + q[:, 1]), atol=1e-14)
    assert np.abs(diff).max() > 0.3
    assert np.allclose(printed[:, :, 1:], true[:, :2, 1:])


def test_jacobian_dot_is_time_derivative(rng):
    q, dq = random_states(rng, 50)
    h = 1e-6
    numeric = (kin.jacobian(q + h * dq) - kin.jacobian(q - h * dq)) / (2 * h)
    assert np.abs(numeric - kin.jacobian_dot(q, dq)).max() < 1e-8


@pytest.mark.parametrize("elbow", ["up", "down"])
def test_ik_fk_round_trip(rng, elbow):
    # random reachable targets: pick joint angles on the branch, map forward, then back
    q = rng.uniform(-np.pi, np.pi, (500, 3))
    q[:, 1] = rng.uniform(0.05, np.pi - 0.05, 500) * (1 if elbow == "up" else -1)
    pose = kin.forward(q)
    back = kin.inverse(pose, elbow=elbow)
    assert np.abs(kin.forward(back) - pose).max() < 1e-10
    wrapped = np.angle(np.exp(1j * (back - q)))
    assert np.abs(wrapped).max() < 1e-8


def test_ik_branches_differ():
    pose = np.array([0.3, 0.2, 0.5])
    up, down = kin.inverse(pose, "up"), kin.inverse(pose, "down")
    assert up[1] > 0 > down[1]
    assert np.allclose(kin.forward(up), pose) and np.allclose(kin.forward(down), pose)


def test_unreachable_target_raises_with_radius():
    with pytest.raises(kin.UnreachableError, match=r"reachable radius is 0 m < r <= 0\.4 m"):
        kin.inverse(np.array([0.7, 0.0, 0.0]))
    with pytest.raises(kin.UnreachableError, match=r"x=0\.7"):
        kin.inverse(np.array([[0.3, 0.0, 0.0], [0.7, 0.0, 0.0]]))
