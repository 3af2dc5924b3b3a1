"""The boundary layer's stability rule (the phi rule): how wide phi must be for the discrete switching
loop to stay stable, thesis §3.2.1 (eqs. 3.55-3.59) on a sampled loop.

Inside the boundary layer the switching part is a gain on s: with the control period dt, the belief's
inverse mass ||M0^-1(q)|| and the switching function's slope u'(0) at s = 0 (1 for sat, about 1.70 for
FIS-1), the sampled loop is s(k+1) = s(k) - p s(k-d), with the loop product
p = dt ||M0^-1|| Gamma u'(0) / phi and d ticks of loop delay.  Its characteristic polynomial
z^(d+1) - z^d + p has every root inside the unit circle only for 0 < p < 2 sin(pi / (2 (2d + 1))):
2, 1.0, 0.618, 0.445 for d = 0, 1, 2, 3 (tests/test_realism.py checks the roots).  The rule raises
phi each tick to dt ||M0^-1|| Gamma u'(0) / p_max where that exceeds the configured phi, with
p_max = loop_gain_max sin(pi / (2 (2d + 1))): ``loop_gain_max`` (1) of the undelayed limit's 2,
shrunk for the delay the controller believes (``believed_delay_s``; the plant's delay stays
unmodeled unless the user declares it).  One module: the bound, the parameters and the per-tick
norm the compiled laws call.
"""

from __future__ import annotations

import math

import numpy as np

from afismc.jit import numba


def delay_limit(d: int) -> float:
    """The largest stable loop product of s(k+1) = s(k) - p s(k-d): 2 sin(pi / (2 (2d + 1)))."""
    return 2.0 * math.sin(math.pi / (2.0 * (2 * int(d) + 1)))


def loop_product_max(loop_gain_max: float, believed_delay_s: float, dt_s: float) -> float:
    """p_max of the rule: ``loop_gain_max`` x sin(pi / (2 (2d + 1))), d = ``believed_delay_s``
    in control ticks of ``dt_s`` (s), rounded; exactly ``loop_gain_max`` without delay."""
    d = int(round(believed_delay_s / dt_s))
    return float(loop_gain_max) if d == 0 else float(loop_gain_max) * delay_limit(d) / 2.0


def no_raise_bound(phi: np.ndarray, rate: np.ndarray) -> float:
    """The largest ||M0^-1|| (kg^-1 m^-2) at which no joint's phi rises, phi_i / rate_i with
    rate_i = dt Gamma_i u'(0) / p_max (inf where a joint's rate is 0)."""
    return float(np.min(np.divide(phi, rate, out=np.full(len(phi), np.inf), where=rate > 0)))


@numba.njit(cache=True, nogil=True, inline="always")
def smallest_eigenvalue_3x3(a00, a01, a02, a11, a12, a22):
    """The smallest eigenvalue of a symmetric 3x3 matrix in closed form (Smith 1961: the
    characteristic cubic solved trigonometrically); no allocation, no LAPACK call."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    if p1 == 0.0:
        return min(a00, min(a11, a22))
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    r = det / (2.0 * p * p * p)
    r = min(1.0, max(-1.0, r))
    return q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _col_dot(M0, r, i, j):
    """(M0^T M0)[i, j] of row r."""
    acc = 0.0
    for k in range(M0.shape[1]):
        acc += M0[r, k, i] * M0[r, k, j]
    return acc


@numba.njit(cache=True, nogil=True, inline="always")
def inverse_mass_norm(M0, r, n, bound, G, L):
    """||M0^-1||_2 of row r, kg^-1 m^-2: 1 / the smallest singular value of M0, the square root of
    the smallest eigenvalue of M0^T M0 (M0 need not be symmetric: the as-printed belief's is not).
    Three joints: in closed form (:func:`smallest_eigenvalue_3x3`, 8x cheaper than LAPACK here);
    other counts: LAPACK's eigvalsh of M0^T M0 (built in the work matrix ``G``), unless
    :func:`surely_below` proves the norm at most ``bound`` (the phi rule's: then no phi rises),
    which returns 0.0 instead (``bound`` 0 always computes; ``L`` is its work matrix).  Tested
    against numpy's norm of the inverse."""
    if n == 3:
        return 1.0 / np.sqrt(smallest_eigenvalue_3x3(_col_dot(M0, r, 0, 0), _col_dot(M0, r, 0, 1),
                                                     _col_dot(M0, r, 0, 2), _col_dot(M0, r, 1, 1),
                                                     _col_dot(M0, r, 1, 2), _col_dot(M0, r, 2, 2)))
    for i in range(n):
        for j in range(n):
            G[i, j] = _col_dot(M0, r, i, j)
    if surely_below(G, n, bound, L):
        return 0.0
    return 1.0 / np.sqrt(np.linalg.eigvalsh(G)[0])


@numba.njit(cache=True, nogil=True)
def surely_below(G, n, bound, L):
    """True when the smallest eigenvalue of the symmetric positive semi-definite ``G`` (here
    M0^T M0; its lower triangle is read) certainly exceeds 1 / bound^2, i.e. ||M0^-1||_2 is at most
    ``bound`` (kg^-1 m^-2), proved without an eigenvalue: the Cholesky factorisation (into ``L``)
    of G - t I with t = (1 + 1e-6) / bound^2 plus 64 n eps trace(G) (more than its rounding
    errors) succeeds only then.  False means "compute it".  Six joints: about 0.2 us against
    LAPACK's 2 us."""
    if bound == np.inf:                                      # no joint's phi can be raised
        return True
    if not bound > 0.0:
        return False
    trace = 0.0
    for i in range(n):
        trace += G[i, i]
    shift = (1.0 + 1e-6) / (bound * bound) + 64.0 * n * 2.220446049250313e-16 * trace
    for j in range(n):                                       # G - shift I = L L^T
        d = G[j, j] - shift
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            x = G[i, j]
            for k in range(j):
                x -= L[i, k] * L[j, k]
            L[i, j] = x / d
    return True


