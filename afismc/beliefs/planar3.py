"""What a controller believes about the planar 3-link arm: the thesis's analytic model.

Two beliefs, one interface (:class:`afismc.beliefs.Belief`), vectorised over leading axes: every
method takes ``q`` (rad) and ``dq`` (rad/s) of shape (..., 3).

* :class:`Planar3Corrected`: Appendix 1's Lagrangian model with its errata fixed, parametrised by
  :class:`Planar3Params` (Table 3.2).  M(q) is symmetric; c(q, dq) = C(q, dq) dq with C built from
  the Christoffel symbols of M, so that dM/dt - 2C is skew-symmetric.
* :class:`Planar3AsPrinted`: the appendix's numeric a11..a33, b1..b3 and g1..g3 exactly as printed,
  errors included (swapped a12 coefficients, cos(theta2+theta3) in a22/a23, a21 = a31 = a32 = 0,
  b terms lacking velocity factors).  Using it gives the controller a real modelling error, as the
  thesis had.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..config import param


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
    """The corrected Lagrangian model (REFERENCE §1): M(q) + C(q, dq) dq + g(q) = tau.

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

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), kg m^2, shape (..., 3, 3)."""
        q = np.asarray(q, dtype=float)
        c2, c3, c23 = np.cos(q[..., 1]), np.cos(q[..., 2]), np.cos(q[..., 1] + q[..., 2])
        M = np.empty(q.shape[:-1] + (3, 3))
        M[..., 0, 0] = self._a + 2 * self._p1 * c2 + 2 * self._p2 * c23 + 2 * self._p3 * c3
        M[..., 0, 1] = M[..., 1, 0] = self._b + self._p1 * c2 + self._p2 * c23 + 2 * self._p3 * c3
        M[..., 0, 2] = M[..., 2, 0] = self._d + self._p2 * c23 + self._p3 * c3
        M[..., 1, 1] = self._b + 2 * self._p3 * c3
        M[..., 1, 2] = M[..., 2, 1] = self._d + self._p3 * c3
        M[..., 2, 2] = self._d
        return M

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
        """c(q, dq) = C(q, dq) dq, N m, shape (..., 3), in closed form."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        s2, s3, s23 = np.sin(q[..., 1]), np.sin(q[..., 2]), np.sin(q[..., 1] + q[..., 2])
        w1, w2, w3 = dq[..., 0], dq[..., 1], dq[..., 2]
        p1, p2, p3 = self._p1, self._p2, self._p3
        # Expanded sum_jk G_ijk dq_j dq_k of coriolis_matrix (checked against it in the tests).
        c1 = (-p1 * s2 * (2 * w1 * w2 + w2**2)
              - p2 * s23 * (w2 + w3) * (2 * w1 + w2 + w3)
              - p3 * s3 * w3 * (2 * w1 + 2 * w2 + w3))
        c2 = (p1 * s2 * w1**2 + p2 * s23 * w1**2
              - p3 * s3 * w3 * (2 * w1 + 2 * w2 + w3))
        c3 = p2 * s23 * w1**2 + p3 * s3 * (w1 + w2) ** 2
        return np.stack([c1, c2, c3], axis=-1)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q), N m, shape (..., 3)."""
        q = np.asarray(q, dtype=float)
        c1 = np.cos(q[..., 0])
        c12 = np.cos(q[..., 0] + q[..., 1])
        c123 = np.cos(q[..., 0] + q[..., 1] + q[..., 2])
        g3 = self._g3 * c123
        g2 = self._g2 * c12 + g3
        g1 = self._g1 * c1 + g2
        return np.stack([g1, g2, g3], axis=-1)

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """N(q, dq) = c(q, dq) + g(q), N m, shape (..., 3)."""
        return self.coriolis(q, dq) + self.gravity(q)

    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None:
        """M(q) into M (B, 3, 3) and N(q, dq) into N (B, 3) for q, dq (B, 3): compiled, no allocation."""
        _corrected_terms(self._consts, _NO_INTS, q, dq, M, N)

    def compiled_terms(self):
        """(kernel, floats, ints): ``kernel(floats, ints, q, dq, M, N)`` is :meth:`terms_into`."""
        return _corrected_terms, self._consts, _NO_INTS

    @property
    def _consts(self) -> np.ndarray:
        c = self.__dict__.get("_consts_array")
        if c is None:
            c = np.array([self._a, self._b, self._d, self._p1, self._p2, self._p3,
                          self._g1, self._g2, self._g3])
            self.__dict__["_consts_array"] = c
        return c


@numba.njit(cache=True, nogil=True)
def _corrected_terms(k, unused, q, dq, M, N):
    """Planar3Corrected's mass_matrix and bias, row by row, in the same closed form."""
    a, b, d, p1, p2, p3, g1, g2, g3 = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
    for r in range(q.shape[0]):
        c2, c3, c23 = np.cos(q[r, 1]), np.cos(q[r, 2]), np.cos(q[r, 1] + q[r, 2])
        s2, s3, s23 = np.sin(q[r, 1]), np.sin(q[r, 2]), np.sin(q[r, 1] + q[r, 2])
        M[r, 0, 0] = a + 2 * p1 * c2 + 2 * p2 * c23 + 2 * p3 * c3
        M[r, 0, 1] = M[r, 1, 0] = b + p1 * c2 + p2 * c23 + 2 * p3 * c3
        M[r, 0, 2] = M[r, 2, 0] = d + p2 * c23 + p3 * c3
        M[r, 1, 1] = b + 2 * p3 * c3
        M[r, 1, 2] = M[r, 2, 1] = d + p3 * c3
        M[r, 2, 2] = d
        w1, w2, w3 = dq[r, 0], dq[r, 1], dq[r, 2]
        c_1 = (-p1 * s2 * (2 * w1 * w2 + w2**2)
               - p2 * s23 * (w2 + w3) * (2 * w1 + w2 + w3)
               - p3 * s3 * w3 * (2 * w1 + 2 * w2 + w3))
        c_2 = (p1 * s2 * w1**2 + p2 * s23 * w1**2
               - p3 * s3 * w3 * (2 * w1 + 2 * w2 + w3))
        c_3 = p2 * s23 * w1**2 + p3 * s3 * (w1 + w2) ** 2
        gg3 = g3 * np.cos(q[r, 0] + q[r, 1] + q[r, 2])
        gg2 = g2 * np.cos(q[r, 0] + q[r, 1]) + gg3
        gg1 = g1 * np.cos(q[r, 0]) + gg2
        N[r, 0] = c_1 + gg1
        N[r, 1] = c_2 + gg2
        N[r, 2] = c_3 + gg3


class Planar3AsPrinted:
    """Appendix 1's numeric model exactly as printed, errors included (see the module docstring).

    The appendix prints b1..b3 on the left of ``M(q) q'' + b + g = tau``; here ``coriolis``
    returns them as printed and ``bias`` = b + g.
    """

    name = "as_printed"
    n_joints = 3

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Printed a_ij, kg m^2, shape (..., 3, 3); not symmetric (a21 = a31 = a32 = 0)."""
        q = np.asarray(q, dtype=float)
        c2, c3, c23 = np.cos(q[..., 1]), np.cos(q[..., 2]), np.cos(q[..., 1] + q[..., 2])
        M = np.zeros(q.shape[:-1] + (3, 3))
        M[..., 0, 0] = 1.65 + 0.12 * c2 + 0.04 * c23 + 0.04 * c3
        M[..., 0, 1] = 1.06 + 0.06 * c3 + 0.04 * c2 + 0.02 * c23      # coefficients swapped
        M[..., 0, 2] = 0.51 + 0.02 * c23 + 0.02 * c3
        M[..., 1, 1] = 1.06 + 0.04 * c23                               # cos(q2+q3) for cos q3
        M[..., 1, 2] = 0.51 + 0.02 * c23                               # cos(q2+q3) for cos q3
        M[..., 2, 2] = 0.51
        return M

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Printed b1, b2, b3, N m, shape (..., 3)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        s2, s3, s23 = np.sin(q[..., 1]), np.sin(q[..., 2]), np.sin(q[..., 1] + q[..., 2])
        w1, w2, w3 = dq[..., 0], dq[..., 1], dq[..., 2]
        b1 = (-0.02 * (2 * w1 * w2 + w2**2) * s2
              - (0.04 * (2 * w1 + w2) * s2 + 0.02 * (2 * w1 + w2 + w3) * s23
                 + 0.02 * (2 * w1 + w2 + w3) * s3))
        b2 = (-(0.02 * (w1**2 + w1 * w2) * s2 + 0.02 * w1 * w2 * s2)
              - (0.04 * (w1**2 + w1 * w2)
                 + 0.02 * (w1**2 + w1 * w2 + w1 * w3) * s23
                 + 0.02 * (w1**2 + 2 * w1 * w2 + w1 * w3 + w2**2 + w2 * w3) * s3
                 + 0.04 * w1 * s2 * w2 + 0.02 * w1 * w2 * s23
                 + 0.02 * (2 * w1 + 2 * w2 + w3) * s3))
        b3 = -(0.02 * (w1**2 + w1 * w2 + w1 * w3) * s23
               + 0.02 * (w1**2 + 2 * w1 * w2 + w1 * w3 + w2**2 + w2 * w3) * s3
               + 0.02 * w1 * w3 * s23 + 0.02 * (w1 * w3 + w2 * w3) * s3)
        return np.stack([b1, b2, b3], axis=-1)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Printed g1, g2, g3, N m (these are right)."""
        q = np.asarray(q, dtype=float)
        c1 = np.cos(q[..., 0])
        c12 = np.cos(q[..., 0] + q[..., 1])
        c123 = np.cos(q[..., 0] + q[..., 1] + q[..., 2])
        return np.stack([4.905 * c1 + 2.943 * c12 + 0.981 * c123,
                         2.943 * c12 + 0.981 * c123,
                         0.981 * c123], axis=-1)

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """b(q, dq) + g(q), N m, shape (..., 3)."""
        return self.coriolis(q, dq) + self.gravity(q)

    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None:
        """M(q) into M (B, 3, 3) and b + g into N (B, 3) for q, dq (B, 3): compiled, no allocation."""
        _as_printed_terms(_NO_FLOATS, _NO_INTS, q, dq, M, N)

    def compiled_terms(self):
        """(kernel, floats, ints): ``kernel(floats, ints, q, dq, M, N)`` is :meth:`terms_into`."""
        return _as_printed_terms, _NO_FLOATS, _NO_INTS


@numba.njit(cache=True, nogil=True)
def _as_printed_terms(unused_f, unused_i, q, dq, M, N):
    """Planar3AsPrinted's mass_matrix and bias, row by row, as printed."""
    for r in range(q.shape[0]):
        c2, c3, c23 = np.cos(q[r, 1]), np.cos(q[r, 2]), np.cos(q[r, 1] + q[r, 2])
        s2, s3, s23 = np.sin(q[r, 1]), np.sin(q[r, 2]), np.sin(q[r, 1] + q[r, 2])
        M[r, :, :] = 0.0
        M[r, 0, 0] = 1.65 + 0.12 * c2 + 0.04 * c23 + 0.04 * c3
        M[r, 0, 1] = 1.06 + 0.06 * c3 + 0.04 * c2 + 0.02 * c23
        M[r, 0, 2] = 0.51 + 0.02 * c23 + 0.02 * c3
        M[r, 1, 1] = 1.06 + 0.04 * c23
        M[r, 1, 2] = 0.51 + 0.02 * c23
        M[r, 2, 2] = 0.51
        w1, w2, w3 = dq[r, 0], dq[r, 1], dq[r, 2]
        b1 = (-0.02 * (2 * w1 * w2 + w2**2) * s2
              - (0.04 * (2 * w1 + w2) * s2 + 0.02 * (2 * w1 + w2 + w3) * s23
                 + 0.02 * (2 * w1 + w2 + w3) * s3))
        b2 = (-(0.02 * (w1**2 + w1 * w2) * s2 + 0.02 * w1 * w2 * s2)
              - (0.04 * (w1**2 + w1 * w2)
                 + 0.02 * (w1**2 + w1 * w2 + w1 * w3) * s23
                 + 0.02 * (w1**2 + 2 * w1 * w2 + w1 * w3 + w2**2 + w2 * w3) * s3
                 + 0.04 * w1 * s2 * w2 + 0.02 * w1 * w2 * s23
                 + 0.02 * (2 * w1 + 2 * w2 + w3) * s3))
        b3 = -(0.02 * (w1**2 + w1 * w2 + w1 * w3) * s23
               + 0.02 * (w1**2 + 2 * w1 * w2 + w1 * w3 + w2**2 + w2 * w3) * s3
               + 0.02 * w1 * w3 * s23 + 0.02 * (w1 * w3 + w2 * w3) * s3)
        c1 = np.cos(q[r, 0])
        c12 = np.cos(q[r, 0] + q[r, 1])
        c123 = np.cos(q[r, 0] + q[r, 1] + q[r, 2])
        N[r, 0] = b1 + 4.905 * c1 + 2.943 * c12 + 0.981 * c123
        N[r, 1] = b2 + 2.943 * c12 + 0.981 * c123
        N[r, 2] = b3 + 0.981 * c123
