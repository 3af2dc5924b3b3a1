"""The planar belief against MuJoCo (the plant), and every erratum of Appendix 1 (docs/errata.md)."""

import numpy as np
import pytest
from helpers import random_states

from afismc.errors import ConfigError
from afismc.robots import Planar3AsPrinted, Planar3Corrected, make_belief


def mujoco_terms(plant, qs, dqs):
    Ms, bs = [], []
    for q, dq in zip(qs, dqs):
        plant.reset(q, dq)
        Ms.append(plant.mass_matrix())
        bs.append(plant.bias_forces())
    return np.array(Ms), np.array(bs)


@pytest.fixture
def states(plant, rng):
    q, dq = random_states(rng, 250)
    M, b = mujoco_terms(plant, q, dq)
    return q, dq, M, b


def test_corrected_matches_mujoco(states):
    q, dq, M, b = states
    belief = Planar3Corrected()
    assert np.abs(belief.mass_matrix(q) - M).max() < 1e-9
    assert np.abs(belief.bias(q, dq) - b).max() < 1e-8


def test_corrected_coriolis_is_christoffel_form(states):
    q, dq, _, _ = states
    belief = Planar3Corrected()
    C = belief.coriolis_matrix(q, dq)
    assert np.abs(np.einsum("...ij,...j->...i", C, dq) - belief.coriolis(q, dq)).max() < 1e-13
    # dM/dt - 2C is skew-symmetric (passivity), a property of the Christoffel form only.
    Mdot = np.einsum("...ijk,...k->...ij", belief.mass_matrix_derivative(q), dq)
    S = Mdot - 2 * C
    assert np.abs(S + np.swapaxes(S, -1, -2)).max() < 1e-13


def test_gravity_matches_mujoco_at_rest(plant, rng):
    q, _ = random_states(rng, 50)
    _, b = mujoco_terms(plant, q, np.zeros_like(q))
    assert np.abs(Planar3Corrected().gravity(q) - b).max() < 1e-9
    assert np.abs(Planar3AsPrinted().gravity(q) - b).max() < 1e-9  # the printed g is right


def test_batch_shapes():
    belief = Planar3Corrected()
    q = np.zeros((4, 5, 3))
    assert belief.mass_matrix(q).shape == (4, 5, 3, 3)
    assert belief.bias(q, q).shape == (4, 5, 3)
    assert belief.mass_matrix(np.zeros(3)).shape == (3, 3)


# --- errata, one test each -------------------------------------------------------------------

def _a12_parts(q):
    return np.cos(q[..., 1]), np.cos(q[..., 2])


def test_erratum_a12_swapped_coefficients(states):
    q, _, M, _ = states
    printed = Planar3AsPrinted().mass_matrix(q)[..., 0, 1]
    c2, c3 = _a12_parts(q)
    # printed - true = (0.04 c2 + 0.06 c3) - (0.06 c2 + 0.04 c3) = 0.02 (c3 - c2): exactly the swap
    assert np.allclose(printed - M[..., 0, 1], 0.02 * (c3 - c2), atol=1e-12)
    assert np.abs(printed - M[..., 0, 1]).max() > 0.03
    assert np.abs(Planar3Corrected().mass_matrix(q)[..., 0, 1] - M[..., 0, 1]).max() < 1e-9


def test_erratum_a22_a23_use_cos_q3(states):
    q, _, M, _ = states
    printed = Planar3AsPrinted().mass_matrix(q)
    c3, c23 = np.cos(q[..., 2]), np.cos(q[..., 1] + q[..., 2])
    assert np.allclose(printed[..., 1, 1] - M[..., 1, 1], 0.04 * (c23 - c3), atol=1e-12)
    assert np.allclose(printed[..., 1, 2] - M[..., 1, 2], 0.02 * (c23 - c3), atol=1e-12)
    corrected = Planar3Corrected().mass_matrix(q)
    assert np.abs(corrected[..., 1, 1:] - M[..., 1, 1:]).max() < 1e-9


def test_erratum_lower_triangle_zero(states):
    q, _, M, _ = states
    printed = Planar3AsPrinted().mass_matrix(q)
    for i, j in ((1, 0), (2, 0), (2, 1)):
        assert np.all(printed[..., i, j] == 0.0)
        assert np.abs(M[..., i, j]).min() > 0.4      # the true M is symmetric with M_ij ~ 0.5..1
        assert np.allclose(M[..., i, j], M[..., j, i], atol=1e-12)
    assert np.abs(Planar3Corrected().mass_matrix(q) - M).max() < 1e-9


def test_erratum_b_lacks_velocity_factors(states):
    q, dq, M, b = states
    printed = Planar3AsPrinted()
    # A true C(q, dq) dq is homogeneous of degree 2 in dq: c(q, k dq) = k^2 c(q, dq).
    k = 3.0
    true = Planar3Corrected()
    assert np.allclose(true.coriolis(q, k * dq), k**2 * true.coriolis(q, dq), atol=1e-12)
    ratio_err = np.abs(printed.coriolis(q, k * dq) - k**2 * printed.coriolis(q, dq)).max()
    assert ratio_err > 0.1, "printed b1..b3 have terms linear in dq (and b2 one without sin)"
    # b2's term 0.04 (w1^2 + w1 w2) has no sin factor: it is nonzero at q2 = q3 = 0 where c vanishes.
    q0 = np.zeros(3)
    dq1 = np.array([1.0, 0.5, 0.0])
    assert np.allclose(true.coriolis(q0, dq1), 0.0, atol=1e-15)
    assert abs(printed.coriolis(q0, dq1)[1]) > 0.05
    # And against MuJoCo: the printed bias misses by the order docs/errata.md states (~1 N m at 2 rad/s).
    g = printed.gravity(q)
    err = np.abs(printed.coriolis(q, dq) + g - b).max()
    assert 0.5 < err < 2.0
    assert np.abs(true.bias(q, dq) - b).max() < 1e-8


def test_as_printed_mass_matrix_error_size(states):
    q, _, M, _ = states
    err = np.abs(Planar3AsPrinted().mass_matrix(q) - M).max()
    assert 1.0 < err < 1.3   # docs/errata.md: up to 1.17 kg m^2


def test_unknown_belief_lists_known():
    with pytest.raises(ConfigError, match="allowed: 'mujoco', 'corrected', 'as_printed'"):
        make_belief("planar3", "exact")
