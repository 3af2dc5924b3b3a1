"""The planar 3-link arm (thesis §3.1): its analytic beliefs, its kinematics and its record.

Everything the project knows of this arm is here and in ``models/planar3.xml``: the closed-form
kinematics of §3.1.1 (:func:`forward`, :func:`jacobian`, :func:`inverse`: the 2D references and
the oracle of the MuJoCo site kinematics), the two beliefs below, and :data:`ROBOT`.

Two beliefs, one interface (:class:`afismc.robots.Belief`), vectorised over leading axes: every
method takes ``q`` (rad) and ``dq`` (rad/s) of shape (..., 3).

* :class:`Planar3Corrected`: Appendix 1's Lagrangian model with its errata fixed, parametrised by
  :class:`Planar3Params` (Table 3.2).  M(q) is symmetric; c(q, dq) = C(q, dq) dq with C built from
  the Christoffel symbols of M, so that dM/dt - 2C is skew-symmetric.
* :class:`Planar3AsPrinted`: the appendix's numeric a11..a33, b1..b3 and g1..g3 exactly as printed,
  errors included (swapped a12 coefficients, cos(theta2+theta3) in a22/a23, a21 = a31 = a32 = 0,
  b terms lacking velocity factors).  Using it gives the controller a real modelling error, as the
  thesis had.

Each model's formulas are written once, in a compiled function of one state
(:func:`_corrected_row`, :func:`_as_printed_row`); the methods apply it to any batch shape, and
``terms_into`` is the controllers' allocation-free call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afismc.config import param
from afismc.jit import numba
from afismc.robots.beliefs import BeliefKernels
from afismc.robots.robot import MODELS_DIR, Robot


@dataclass(frozen=True)
class Planar3Params:
    """Physical parameters of Table 3.2 (SI units)."""

    lengths_m: tuple[float, float, float] = param((0.2, 0.2, 0.2), gt=0.0)
    masses_kg: tuple[float, float, float] = param((1.0, 1.0, 1.0), gt=0.0)
    com_m: tuple[float, float, float] = param((0.1, 0.1, 0.1), ge=0.0, doc="joint to centre of mass")
    inertia_kg_m2: tuple[float, float, float] = param((0.5, 0.5, 0.5), gt=0.0,
                                                      doc="about the joint normal at the CoM")
    gravity_m_s2: float = param(9.81, ge=0.0)


_NO_FLOATS = np.zeros(1)
_NO_INTS = np.zeros(1, dtype=np.int64)


class Planar3Corrected:
    """The corrected Lagrangian model: M(q) + C(q, dq) dq + g(q) = tau (thesis §3.1.2 and Appendix 1,
    with the errata listed on the docs' Errata page).

    With the defaults, M11 = 1.65 + 0.12 cos q2 + 0.04 cos(q2+q3) + 0.04 cos q3, and so on.
    """

    name = "corrected"
    n_joints = 3

    def __init__(self, params: Planar3Params = Planar3Params()):
        self.params = params
        (L1, L2, _), (m1, m2, m3), (l1, l2, l3), (I1, I2, I3) = (
            params.lengths_m, params.masses_kg, params.com_m, params.inertia_kg_m2)
        # M = [[a + 2p1 c2 + 2p2 c23 + 2p3 c3, b + p1 c2 + p2 c23 + 2p3 c3, d + p2 c23 + p3 c3],
        #      [.,                             b + 2p3 c3,                 d + p3 c3],
        #      [.,                             .,                          d]]
        self._a = m1 * l1**2 + m2 * (L1**2 + l2**2) + m3 * (L1**2 + L2**2 + l3**2) + I1 + I2 + I3
        self._b = m2 * l2**2 + m3 * (L2**2 + l3**2) + I2 + I3
        self._d = m3 * l3**2 + I3
        self._p1 = m2 * L1 * l2 + m3 * L1 * L2
        self._p2 = m3 * L1 * l3
        self._p3 = m3 * L2 * l3
        g = params.gravity_m_s2
        self._g1 = g * (m1 * l1 + (m2 + m3) * L1)
        self._g2 = g * (m2 * l2 + m3 * L2)
        self._g3 = g * m3 * l3
        # the same constants packed for the compiled kernel
        self._consts = np.array([self._a, self._b, self._d, self._p1, self._p2, self._p3,
                                 self._g1, self._g2, self._g3])

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), kg m^2, shape (..., 3, 3)."""
        return _parts(_corrected_parts, self._consts, q, None)[0]

    def mass_matrix_derivative(self, q: np.ndarray) -> np.ndarray:
        """dM_ij/dq_k, shape (..., 3, 3, 3) indexed [i, j, k]."""
        q = np.asarray(q, dtype=float)
        s2, s3, s23 = np.sin(q[..., 1]), np.sin(q[..., 2]), np.sin(q[..., 1] + q[..., 2])
        p1, p2, p3 = self._p1, self._p2, self._p3
        D = np.zeros(q.shape[:-1] + (3, 3, 3))
        # k = 1 (q2)
        D[..., 0, 0, 1] = -2 * p1 * s2 - 2 * p2 * s23
        D[..., 0, 1, 1] = D[..., 1, 0, 1] = -p1 * s2 - p2 * s23
        D[..., 0, 2, 1] = D[..., 2, 0, 1] = -p2 * s23
        # k = 2 (q3)
        D[..., 0, 0, 2] = -2 * p2 * s23 - 2 * p3 * s3
        D[..., 0, 1, 2] = D[..., 1, 0, 2] = -p2 * s23 - 2 * p3 * s3
        D[..., 0, 2, 2] = D[..., 2, 0, 2] = -p2 * s23 - p3 * s3
        D[..., 1, 1, 2] = -2 * p3 * s3
        D[..., 1, 2, 2] = D[..., 2, 1, 2] = -p3 * s3
        return D

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, dq) from the Christoffel symbols of the first kind, N m s/rad, shape (..., 3, 3).

        C_ij = sum_k G_ijk dq_k with G_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2.
        """
        D = self.mass_matrix_derivative(q)
        gamma = 0.5 * (D + np.swapaxes(D, -1, -2) - np.moveaxis(D, -1, -3))
        return np.einsum("...ijk,...k->...ij", gamma, np.asarray(dq, dtype=float))

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """c(q, dq) = C(q, dq) dq, N m, shape (..., 3), in closed form (see :func:`_corrected_row`)."""
        return _parts(_corrected_parts, self._consts, q, dq)[1]

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q), N m, shape (..., 3)."""
        return _parts(_corrected_parts, self._consts, q, None)[2]

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """N(q, dq) = c(q, dq) + g(q), N m, shape (..., 3)."""
        _, c, g = _parts(_corrected_parts, self._consts, q, dq)
        return c + g

    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None:
        """M(q) into M (B, 3, 3) and N(q, dq) into N (B, 3) for q, dq (B, 3): compiled, no allocation."""
        _corrected_terms(self._consts, _NO_INTS, q, dq, M, N)

    def gravity_into(self, q: np.ndarray, g: np.ndarray) -> None:
        """g(q) into g (B, 3) for q (B, 3): compiled, no allocation."""
        _corrected_gravity(self._consts, _NO_INTS, q, g)

    def kernels(self) -> BeliefKernels:
        """The compiled calls of :meth:`terms_into` and :meth:`gravity_into` with their parameters."""
        return BeliefKernels(_corrected_terms, _corrected_gravity, self._consts, _NO_INTS)


@numba.njit(cache=True, nogil=True, inline="always")
def _corrected_row(k, q, dq, M, c, g):
    """The corrected model at one state: M(q) into M (3, 3), c(q, dq) into c, g(q) into g.

    M = [[a + 2p1 c2 + 2p2 c23 + 2p3 c3, b + p1 c2 + p2 c23 + 2p3 c3, d + p2 c23 + p3 c3],
         [.,                             b + 2p3 c3,                 d + p3 c3],
         [.,                             .,                          d]]
    c is sum_jk G_ijk dq_j dq_k of :meth:`Planar3Corrected.coriolis_matrix`, expanded (the tests
    check it against the Christoffel symbols of M).
    """
    a, b, d, p1, p2, p3, g1, g2, g3 = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] + q[2])
    s2, s3, s23 = np.sin(q[1]), np.sin(q[2]), np.sin(q[1] + q[2])
    M[0, 0] = a + 2 * p1 * c2 + 2 * p2 * c23 + 2 * p3 * c3
    M[0, 1] = M[1, 0] = b + p1 * c2 + p2 * c23 + 2 * p3 * c3
    M[0, 2] = M[2, 0] = d + p2 * c23 + p3 * c3
    M[1, 1] = b + 2 * p3 * c3
    M[1, 2] = M[2, 1] = d + p3 * c3
    M[2, 2] = d
    w1, w2, w3 = dq[0], dq[1], dq[2]
    c[0] = (-p1 * s2 * (2 * w1 * w2 + w2**2)
            - p2 * s23 * (w2 + w3) * (2 * w1 + w2 + w3)
            - p3 * s3 * w3 * (2 * w1 + 2 * w2 + w3))
    c[1] = (p1 * s2 * w1**2 + p2 * s23 * w1**2
            - p3 * s3 * w3 * (2 * w1 + 2 * w2 + w3))
    c[2] = p2 * s23 * w1**2 + p3 * s3 * (w1 + w2) ** 2
    g[2] = g3 * np.cos(q[0] + q[1] + q[2])
    g[1] = g2 * np.cos(q[0] + q[1]) + g[2]
    g[0] = g1 * np.cos(q[0]) + g[1]


@numba.njit(cache=True, nogil=True)
def _corrected_parts(k, q, dq, M, C, G):
    for r in range(q.shape[0]):
        _corrected_row(k, q[r], dq[r], M[r], C[r], G[r])


@numba.njit(cache=True, nogil=True, inline="always")
def _corrected_terms(k, unused, q, dq, M, N):
    """M(q) and N = c + g for each row (the controllers' call)."""
    c = np.empty(3)
    g = np.empty(3)
    for r in range(q.shape[0]):
        _corrected_row(k, q[r], dq[r], M[r], c, g)
        for i in range(3):
            N[r, i] = c[i] + g[i]


@numba.njit(cache=True, nogil=True, inline="always")
def _corrected_gravity(k, unused, q, g):
    """g(q) for each row (g does not depend on dq; the row function is evaluated at dq = 0)."""
    M = np.empty((3, 3))
    c = np.empty(3)
    zero = np.zeros(3)
    for r in range(q.shape[0]):
        _corrected_row(k, q[r], zero, M, c, g[r])


def _parts(kernel, consts, q, dq):
    """(M, c, g) of a planar belief for q, dq of any shape (..., 3), from its compiled kernel."""
    q = np.asarray(q, dtype=float)
    dq = np.zeros_like(q) if dq is None else np.asarray(dq, dtype=float)
    q, dq = np.broadcast_arrays(q, dq)
    shape = q.shape[:-1]
    q2 = np.ascontiguousarray(q.reshape(-1, 3))
    dq2 = np.ascontiguousarray(dq.reshape(-1, 3))
    B = len(q2)
    M, C, G = np.empty((B, 3, 3)), np.empty((B, 3)), np.empty((B, 3))
    kernel(consts, q2, dq2, M, C, G)
    return M.reshape(shape + (3, 3)), C.reshape(shape + (3,)), G.reshape(shape + (3,))


class Planar3AsPrinted:
    """Appendix 1's numeric model exactly as printed, errors included (see the module docstring).

    The appendix prints b1..b3 on the left of ``M(q) q'' + b + g = tau``; here ``coriolis``
    returns them as printed and ``bias`` = b + g.
    """

    name = "as_printed"
    n_joints = 3

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Printed a_ij, kg m^2, shape (..., 3, 3); not symmetric (a21 = a31 = a32 = 0)."""
        return _parts(_as_printed_parts, _NO_FLOATS, q, None)[0]

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Printed b1, b2, b3, N m, shape (..., 3)."""
        return _parts(_as_printed_parts, _NO_FLOATS, q, dq)[1]

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Printed g1, g2, g3, N m (these are right)."""
        return _parts(_as_printed_parts, _NO_FLOATS, q, None)[2]

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """b(q, dq) + g(q), N m, shape (..., 3)."""
        _, b, g = _parts(_as_printed_parts, _NO_FLOATS, q, dq)
        return b + g

    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None:
        """M(q) into M (B, 3, 3) and b + g into N (B, 3) for q, dq (B, 3): compiled, no allocation."""
        _as_printed_terms(_NO_FLOATS, _NO_INTS, q, dq, M, N)

    def gravity_into(self, q: np.ndarray, g: np.ndarray) -> None:
        """The printed g(q) into g (B, 3) for q (B, 3): compiled, no allocation."""
        _as_printed_gravity(_NO_FLOATS, _NO_INTS, q, g)

    def kernels(self) -> BeliefKernels:
        """The compiled calls of :meth:`terms_into` and :meth:`gravity_into` with their parameters."""
        return BeliefKernels(_as_printed_terms, _as_printed_gravity, _NO_FLOATS, _NO_INTS)


@numba.njit(cache=True, nogil=True, inline="always")
def _as_printed_row(q, dq, M, bv, g):
    """Appendix 1 exactly as printed, at one state: a_ij into M, b1..b3 into bv, g1..g3 into g."""
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] + q[2])
    s2, s3, s23 = np.sin(q[1]), np.sin(q[2]), np.sin(q[1] + q[2])
    M[:, :] = 0.0
    M[0, 0] = 1.65 + 0.12 * c2 + 0.04 * c23 + 0.04 * c3
    M[0, 1] = 1.06 + 0.06 * c3 + 0.04 * c2 + 0.02 * c23      # coefficients swapped
    M[0, 2] = 0.51 + 0.02 * c23 + 0.02 * c3
    M[1, 1] = 1.06 + 0.04 * c23                               # cos(q2+q3) for cos q3
    M[1, 2] = 0.51 + 0.02 * c23                               # cos(q2+q3) for cos q3
    M[2, 2] = 0.51
    w1, w2, w3 = dq[0], dq[1], dq[2]
    bv[0] = (-0.02 * (2 * w1 * w2 + w2**2) * s2
             - (0.04 * (2 * w1 + w2) * s2 + 0.02 * (2 * w1 + w2 + w3) * s23
                + 0.02 * (2 * w1 + w2 + w3) * s3))
    bv[1] = (-(0.02 * (w1**2 + w1 * w2) * s2 + 0.02 * w1 * w2 * s2)
             - (0.04 * (w1**2 + w1 * w2)
                + 0.02 * (w1**2 + w1 * w2 + w1 * w3) * s23
                + 0.02 * (w1**2 + 2 * w1 * w2 + w1 * w3 + w2**2 + w2 * w3) * s3
                + 0.04 * w1 * s2 * w2 + 0.02 * w1 * w2 * s23
                + 0.02 * (2 * w1 + 2 * w2 + w3) * s3))
    bv[2] = -(0.02 * (w1**2 + w1 * w2 + w1 * w3) * s23
              + 0.02 * (w1**2 + 2 * w1 * w2 + w1 * w3 + w2**2 + w2 * w3) * s3
              + 0.02 * w1 * w3 * s23 + 0.02 * (w1 * w3 + w2 * w3) * s3)
    c1 = np.cos(q[0])
    c12 = np.cos(q[0] + q[1])
    c123 = np.cos(q[0] + q[1] + q[2])
    g[0] = 4.905 * c1 + 2.943 * c12 + 0.981 * c123
    g[1] = 2.943 * c12 + 0.981 * c123
    g[2] = 0.981 * c123


@numba.njit(cache=True, nogil=True)
def _as_printed_parts(unused, q, dq, M, C, G):
    for r in range(q.shape[0]):
        _as_printed_row(q[r], dq[r], M[r], C[r], G[r])


@numba.njit(cache=True, nogil=True, inline="always")
def _as_printed_terms(unused_f, unused_i, q, dq, M, N):
    """The printed M(q) and N = b + g for each row (the controllers' call)."""
    bv = np.empty(3)
    g = np.empty(3)
    for r in range(q.shape[0]):
        _as_printed_row(q[r], dq[r], M[r], bv, g)
        for i in range(3):
            N[r, i] = bv[i] + g[i]


@numba.njit(cache=True, nogil=True, inline="always")
def _as_printed_gravity(unused_f, unused_i, q, g):
    """The printed g(q) for each row (evaluated at dq = 0; g does not depend on it)."""
    M = np.empty((3, 3))
    bv = np.empty(3)
    zero = np.zeros(3)
    for r in range(q.shape[0]):
        _as_printed_row(q[r], zero, M, bv, g[r])


# --- kinematics (thesis §3.1.1) ------------------------------------------------------------------
#
# Kinematics of the planar 3-link arm (thesis §3.1.1), vectorised over leading axes.
#
# Thesis coordinates (X, Y) are the arm's plane; in the MuJoCo world they are (x, z) (see
# ``models/planar3.xml``).  A pose is (x_m, y_m, phi_rad), phi = q1 + q2 + q3 the tool orientation.

LENGTHS_M = (0.2, 0.2, 0.2)


class UnreachableError(ValueError):
    """An inverse-kinematics target outside the arm's workspace."""


def forward(q: np.ndarray, lengths_m=LENGTHS_M) -> np.ndarray:
    """Tool pose (x m, y m, phi rad) of eqs. 3.10-3.12 and 3.16; shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    L1, L2, L3 = lengths_m
    a1 = q[..., 0]
    a12 = a1 + q[..., 1]
    a123 = a12 + q[..., 2]
    x = L1 * np.cos(a1) + L2 * np.cos(a12) + L3 * np.cos(a123)
    y = L1 * np.sin(a1) + L2 * np.sin(a12) + L3 * np.sin(a123)
    return np.stack([x, y, a123], axis=-1)


def jacobian(q: np.ndarray, lengths_m=LENGTHS_M) -> np.ndarray:
    """d(x, y, phi)/dq, corrected eq. 3.14 plus the orientation row; shape (..., 3, 3).

    The thesis prints a11 = +L2 sin(q1+q2) - ...; the derivative of eq. 3.11 is
    -L1 sin q1 - L2 sin(q1+q2) - L3 sin(q1+q2+q3).
    """
    q = np.asarray(q, dtype=float)
    L1, L2, L3 = lengths_m
    a1 = q[..., 0]
    a12 = a1 + q[..., 1]
    a123 = a12 + q[..., 2]
    s1, s12, s123 = L1 * np.sin(a1), L2 * np.sin(a12), L3 * np.sin(a123)
    c1, c12, c123 = L1 * np.cos(a1), L2 * np.cos(a12), L3 * np.cos(a123)
    J = np.empty(q.shape[:-1] + (3, 3))
    J[..., 0, 0] = -s1 - s12 - s123
    J[..., 0, 1] = -s12 - s123
    J[..., 0, 2] = -s123
    J[..., 1, 0] = c1 + c12 + c123
    J[..., 1, 1] = c12 + c123
    J[..., 1, 2] = c123
    J[..., 2, :] = 1.0
    return J


def jacobian_as_printed(q: np.ndarray, lengths_m=LENGTHS_M) -> np.ndarray:
    """Eq. 3.14 exactly as printed (2 x 3, a11 with the wrong sign of L2 sin(q1+q2))."""
    J = jacobian(q, lengths_m)[..., :2, :].copy()
    q = np.asarray(q, dtype=float)
    J[..., 0, 0] += 2 * lengths_m[1] * np.sin(q[..., 0] + q[..., 1])
    return J


def jacobian_dot(q: np.ndarray, dq: np.ndarray, lengths_m=LENGTHS_M) -> np.ndarray:
    """dJ/dt for :func:`jacobian`, shape (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    L1, L2, L3 = lengths_m
    a1 = q[..., 0]
    a12 = a1 + q[..., 1]
    a123 = a12 + q[..., 2]
    w1 = dq[..., 0]
    w12 = w1 + dq[..., 1]
    w123 = w12 + dq[..., 2]
    c1, c12, c123 = L1 * np.cos(a1) * w1, L2 * np.cos(a12) * w12, L3 * np.cos(a123) * w123
    s1, s12, s123 = L1 * np.sin(a1) * w1, L2 * np.sin(a12) * w12, L3 * np.sin(a123) * w123
    Jd = np.zeros(q.shape[:-1] + (3, 3))
    Jd[..., 0, 0] = -c1 - c12 - c123
    Jd[..., 0, 1] = -c12 - c123
    Jd[..., 0, 2] = -c123
    Jd[..., 1, 0] = -s1 - s12 - s123
    Jd[..., 1, 1] = -s12 - s123
    Jd[..., 1, 2] = -s123
    return Jd


def reach_m(lengths_m=LENGTHS_M) -> tuple[float, float]:
    """(inner, outer) radius of the wrist-point workspace, m."""
    L1, L2, _ = lengths_m
    return abs(L1 - L2), L1 + L2


def inverse(pose: np.ndarray, elbow: str = "up", lengths_m=LENGTHS_M) -> np.ndarray:
    """Joint angles for tool pose (x m, y m, phi rad): the geometric method of eqs. 3.17-3.22.

    ``elbow="up"`` is the printed branch (theta2 = pi - beta >= 0, theta1 = alpha - gamma);
    ``"down"`` the mirror one (theta2 = beta - pi, theta1 = alpha + gamma).  Raises
    :class:`UnreachableError` giving the target and the reachable radius when the wrist point
    (eqs. 3.17-3.18) is outside the annulus the first two links reach.
    """
    if elbow not in ("up", "down"):
        raise ValueError(f"elbow must be 'up' or 'down', got {elbow!r}")
    pose = np.asarray(pose, dtype=float)
    L1, L2, L3 = lengths_m
    x, y, phi = pose[..., 0], pose[..., 1], pose[..., 2]
    xw = x - L3 * np.cos(phi)                      # eq. 3.17
    yw = y - L3 * np.sin(phi)                      # eq. 3.18
    r2 = xw**2 + yw**2
    r = np.sqrt(r2)
    inner, outer = reach_m(lengths_m)
    tol = 1e-12
    bad = (r > outer + tol) | (r < inner - tol) | (r < 1e-9)
    if np.any(bad):
        i = np.unravel_index(int(np.argmax(bad)), bad.shape) if bad.ndim else ()
        raise UnreachableError(
            f"target (x={float(x[i]):.6g} m, y={float(y[i]):.6g} m, phi={float(phi[i]):.6g} rad) is "
            f"unreachable: its wrist point is at r = {float(r[i]):.6g} m, the reachable radius is "
            f"{inner:.6g} m < r <= {outer:.6g} m")
    beta = np.arccos(np.clip((L1**2 + L2**2 - r2) / (2 * L1 * L2), -1.0, 1.0))   # eq. 3.20
    gamma = np.arccos(np.clip((r2 + L1**2 - L2**2) / (2 * r * L1), -1.0, 1.0))   # eq. 3.21
    alpha = np.arctan2(yw, xw)
    if elbow == "up":
        q2 = np.pi - beta
        q1 = alpha - gamma
    else:
        q2 = beta - np.pi
        q1 = alpha + gamma
    q3 = phi - q1 - q2                                                          # eq. 3.22
    return np.stack([q1, q2, q3], axis=-1)


def _tool_position(weld: tuple[str, ...], weld_rad: tuple[float, ...]):
    """The closed-form tool point (eqs. 3.11-3.12; thesis (X, Y) is world (x, z)), q (N, 3) -> (N, 3) m."""
    if weld:
        return None                          # the closed form is for the whole arm; MuJoCo's otherwise

    def tool(q):
        pose = forward(q)
        return np.stack([pose[:, 0], np.zeros(len(q)), pose[:, 1]], axis=-1)
    return tool


#: the planar 3-link arm of the thesis (Table 3.2, models/planar3.xml)
ROBOT = Robot(name="planar3", mjcf_path=MODELS_DIR / "planar3.xml", joints=("j1", "j2", "j3"),
              actuators=("m1", "m2", "m3"), links=("link1", "link2", "link3"), site="tip",
              beliefs={"corrected": lambda weld, weld_rad: Planar3Corrected(),
                       "as_printed": lambda weld, weld_rad: Planar3AsPrinted()},
              tool_position=_tool_position, default_belief="corrected")
