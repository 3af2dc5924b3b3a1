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
unmodeled unless the user declares it).

With several joints the loop is s(k+1) = s(k) - A s(k-d), A = dt M0^-1 D, D = diag(Gamma_i u'(0) /
phi_i); A's eigenvalues are real and positive (A is similar to dt D^1/2 M0^-1 D^1/2), so each
eigenmode is the scalar loop above and the loop is stable when the spectral radius of A is below
the limit.  Two sufficient rules bound it:

* ``"discrete_stability"`` (every joint alike): rho(A) <= dt ||M0^-1||_2 max_i D_i, so every
  phi_i >= dt ||M0^-1||_2 Gamma_i u'(0) / p_max.  The lightest link's inverse mass sets every
  joint's layer;
* ``"per_joint"``: rho(A) = rho(D M0^-1) <= ||D M0^-1||_inf = max_i D_i r_i with r_i = sum_j
  |(M0^-1)_ij| (row i; Gershgorin), so phi_i >= dt r_i Gamma_i u'(0) / p_max widens each joint's
  layer by its own row only.  Each tick the rule takes, of the two vectors of phi, the one that
  raises the layers less (the smaller sum of log(phi_i / phi0_i); the first rule on a tie), so where
  the first rule raises nothing the result is the first rule's, bit for bit.

One module: the bounds, the parameters and the per-tick norms the compiled laws call.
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


#: the certified relative accuracy of the smallest eigenvalue of M0^T M0 found by inverse iteration
#: (:func:`smallest_eigenvalue_certified`): ||M0^-1|| is then within half of it, 5e-9 relative
EIG_REL_TOL = 1e-8
#: inverse iteration's steps at most per tick (warm-started, two suffice on the shipped arms)
MAX_STEPS = 8


@numba.njit(cache=True, nogil=True, inline="always")
def inverse_mass_norm(M0, r, n, bound, W, L):
    """||M0^-1||_2 of row r, kg^-1 m^-2: 1 / the smallest singular value of M0, the square root of
    the smallest eigenvalue of M0^T M0 (M0 need not be symmetric: the as-printed belief's is not).
    Three joints: in closed form (:func:`smallest_eigenvalue_3x3`, 8x cheaper than LAPACK here);
    other counts: of G = M0^T M0 (built in ``W[:n]``), 0.0 when :func:`surely_below` proves the
    norm at most ``bound`` (the phi rule's: then no phi rises; ``bound`` 0 always computes), else by
    inverse iteration warm-started from row r's last eigenvector ``W[n + r]``
    (:func:`smallest_eigenvalue_certified`, the norm to :data:`EIG_REL_TOL` / 2), LAPACK's eigh where
    that is not certified.  ``W`` is (n + B + 1, n): G, the B rows' eigenvectors, a work vector; ``L``
    (2, n, n) two work matrices.  Tested against numpy's norm of the inverse."""
    if n == 3:
        return 1.0 / np.sqrt(smallest_eigenvalue_3x3(_col_dot(M0, r, 0, 0), _col_dot(M0, r, 0, 1),
                                                     _col_dot(M0, r, 0, 2), _col_dot(M0, r, 1, 1),
                                                     _col_dot(M0, r, 1, 2), _col_dot(M0, r, 2, 2)))
    return _inverse_mass_norm_n(M0, r, n, bound, W, L)


@numba.njit(cache=True, nogil=True)
def _inverse_mass_norm_n(M0, r, n, bound, W, L):
    """:func:`inverse_mass_norm` of other than three joints (not inlined: the law's loop stays small).

    A symmetric M0 (every belief's but the as-printed one) is symmetric positive definite, so its
    norm is 1 / its own smallest eigenvalue: that eigenvalue is found, to half the tolerance, on M0
    itself rather than on M0^T M0 (no product to build, and its eigenvalues are half as clustered
    in the ratio that sets inverse iteration's rate)."""
    G, V, w = W[:n], W[n:-1], W[-1]
    sym = True
    for i in range(n):
        for j in range(i):
            if M0[r, i, j] != M0[r, j, i]:
                sym = False
    power = 1 if sym else 2                                  # G = M0 or M0^T M0 (its lower triangle)
    for i in range(n):
        for j in range(i + 1):
            G[i, j] = M0[r, i, j] if sym else _col_dot(M0, r, i, j)
    if surely_below(G, n, bound, L[0], power):
        return 0.0
    lam = smallest_eigenvalue_certified(G, n, L[0], L[1], V, r, w, EIG_REL_TOL * power / 2.0)
    if lam < 0.0:                                            # not certified: LAPACK, and a new start
        lam = _smallest_eigh(G, n, V, r)
    return 1.0 / lam if sym else 1.0 / np.sqrt(lam)


@numba.njit(cache=True, nogil=True)
def _smallest_eigh(G, n, V, r):
    """LAPACK's smallest eigenvalue of ``G`` (its lower triangle, mirrored first); its eigenvector,
    scaled by it, becomes row r's start ``V[r]`` (:func:`smallest_eigenvalue_certified`)."""
    for i in range(n):
        for j in range(i):
            G[j, i] = G[i, j]
    vals, vecs = np.linalg.eigh(G)
    for i in range(n):
        V[r, i] = vals[0] * vecs[i, 0]
    return vals[0]


@numba.njit(cache=True, nogil=True, inline="always")
def _cholesky_shifted(G, n, shift, L):
    """L L^T = G - shift I (G's lower triangle read) into ``L``; False where a pivot is not positive
    (then G - shift I is not positive definite, up to rounding)."""
    for j in range(n):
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


@numba.njit(cache=True, nogil=True, inline="always")
def _rounding_margin(G, n):
    """More than the rounding error of a Cholesky factorisation of G: 64 n eps trace(G)."""
    trace = 0.0
    for i in range(n):
        trace += G[i, i]
    return 64.0 * n * 2.220446049250313e-16 * trace


@numba.njit(cache=True, nogil=True, inline="always")
def _rayleigh(G, n, V, r):
    """v^T G v for v = V[r] (G symmetric, its lower triangle read)."""
    lam = 0.0
    for i in range(n):
        acc = G[i, i] * V[r, i]
        for j in range(n):
            if j != i:
                acc += (G[i, j] if i > j else G[j, i]) * V[r, j]
        lam += V[r, i] * acc
    return lam


#: how far below the last tick's smallest eigenvalue inverse iteration shifts G (relative): close
#: enough that one step gains three digits where the two smallest are 3 % apart, far enough that the
#: eigenvalue rarely falls below the shift between ticks (then the shift is 0)
SHIFT_BELOW = 1e-3


@numba.njit(cache=True, nogil=True)
def smallest_eigenvalue_certified(G, n, L, C, V, r, w, rel_tol):
    """The smallest eigenvalue of the symmetric positive definite ``G`` (lower triangle read),
    certified to ``rel_tol``, or -1.0 when not certified (the caller then computes it exactly).
    ``L`` and ``C`` are (n, n) work matrices (the shifted G's factor, the certificate's).

    ``V[r]`` carries row r's last eigenvector scaled by its eigenvalue (zeros: none yet).  That
    vector's own Rayleigh quotient is tried first (the certificate below; most ticks it holds:
    the eigenvector moves little in a tick, and the quotient's error is its squared move).  Else steps of
    inverse iteration on G - sigma I, sigma that eigenvalue less :data:`SHIFT_BELOW` of it (0 where
    G - sigma I is not positive definite, or on a first call: then from a flat start), at most
    :data:`MAX_STEPS`, give the Rayleigh quotient lam = v^T G v >= lambda_min.  After each step a
    Cholesky factorisation of G - t I with t = lam (1 - rel_tol) plus :func:`_rounding_margin`
    succeeds only if lambda_min > lam (1 - rel_tol): lam is returned (and lam v kept in ``V[r]``)
    as soon as it does.  The shift is what makes one or two steps enough where the two smallest
    eigenvalues are close (the UR5e's are 3 % apart: unshifted, each step gained 3 %, and eight
    steps were not enough)."""
    norm = 0.0
    for i in range(n):
        norm += V[r, i] * V[r, i]
    norm = np.sqrt(norm)
    margin = _rounding_margin(G, n)
    if norm > 0.0:                      # the last eigenvector's quotient, certified as it is
        lam = _rayleigh(G, n, V, r) / (norm * norm)
        if _certified(G, n, lam, rel_tol, margin, C):
            for i in range(n):
                V[r, i] *= lam / norm
            return lam
    sigma = norm * (1.0 - SHIFT_BELOW)
    if not (norm > 0.0 and _cholesky_shifted(G, n, sigma, L)):
        sigma = 0.0
        if not _cholesky_shifted(G, n, 0.0, L):
            return -1.0
    if not norm > 0.0:
        for i in range(n):
            V[r, i] = 1.0
    for _ in range(MAX_STEPS):
        for i in range(n):                                   # L y = v
            x = V[r, i]
            for k in range(i):
                x -= L[i, k] * w[k]
            w[i] = x / L[i, i]
        for i in range(n - 1, -1, -1):                       # L^T x = y
            x = w[i]
            for k in range(i + 1, n):
                x -= L[k, i] * w[k]
            w[i] = x / L[i, i]
        norm = 0.0
        for i in range(n):
            norm += w[i] * w[i]
        norm = np.sqrt(norm)
        for i in range(n):
            V[r, i] = w[i] / norm
        lam = _rayleigh(G, n, V, r)
        if _certified(G, n, lam, rel_tol, margin, C):
            for i in range(n):
                V[r, i] *= lam
            return lam
    return -1.0


@numba.njit(cache=True, nogil=True, inline="always")
def _certified(G, n, lam, rel_tol, margin, C):
    """Whether lambda_min(G) > lam (1 - rel_tol) is proved: the Cholesky factorisation (into ``C``)
    of G - t I, t = lam (1 - rel_tol) plus the rounding ``margin``, succeeds."""
    shift = lam * (1.0 - rel_tol) + margin
    return lam > 0.0 and shift < lam and _cholesky_shifted(G, n, shift, C)


@numba.njit(cache=True, nogil=True)
def surely_below(G, n, bound, L, power=2):
    """True when the smallest eigenvalue of the symmetric positive semi-definite ``G`` (M0^T M0,
    ``power`` 2, or a symmetric M0 itself, ``power`` 1; its lower triangle is read) certainly
    exceeds 1 / bound^power, i.e. ||M0^-1||_2 is at most ``bound`` (kg^-1 m^-2), proved without an
    eigenvalue: the Cholesky factorisation (into ``L``) of G - t I with t = (1 + 1e-6) /
    bound^power plus 64 n eps trace(G) (more than its rounding errors) succeeds only then.  False
    means "compute it".  Six joints: about 0.2 us against LAPACK's 2 us."""
    if bound == np.inf:                                      # no joint's phi can be raised
        return True
    if not bound > 0.0:
        return False
    return _cholesky_shifted(G, n, (1.0 + 1e-6) / (bound * bound if power == 2 else bound)
                             + _rounding_margin(G, n), L)


#: the rule's modes in the compiled laws' parameters
RULE_OFF, RULE_UNIFORM, RULE_PER_JOINT = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def inverse_row_sums(M0, r, n, W, out):
    """out[i] = sum_j |(M0^-1)_ij| of row r's M0 (kg^-1 m^-2), by Gauss-Jordan elimination with
    partial pivoting in the work matrix ``W`` (n, 2n); no allocation.  Tested against numpy's
    inverse."""
    for i in range(n):
        for j in range(n):
            W[i, j] = M0[r, i, j]
            W[i, n + j] = 1.0 if i == j else 0.0
    for c in range(n):
        piv = c
        for i in range(c + 1, n):
            if abs(W[i, c]) > abs(W[piv, c]):
                piv = i
        if piv != c:
            for j in range(2 * n):
                W[c, j], W[piv, j] = W[piv, j], W[c, j]
        d = W[c, c]
        for j in range(2 * n):
            W[c, j] /= d
        for i in range(n):
            if i != c:
                f = W[i, c]
                if f != 0.0:
                    for j in range(2 * n):
                        W[i, j] -= f * W[c, j]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += abs(W[i, n + j])
        out[i] = acc


@numba.njit(cache=True, nogil=True)
def per_joint_wins(need_uniform, row_need, phi0, n):
    """Whether the per-joint vector (phi_i >= row_need_i) raises the layers less than the uniform
    one (phi_i >= need_uniform_i): the smaller sum of log(max(phi0, need) / phi0)."""
    a = 0.0
    b = 0.0
    for i in range(n):
        if need_uniform[i] > phi0[i]:
            a += np.log(need_uniform[i] / phi0[i])
        if row_need[i] > phi0[i]:
            b += np.log(row_need[i] / phi0[i])
    return b < a


def boundary_layers(M0: np.ndarray, phi0: np.ndarray, rate: np.ndarray, mode: int) -> np.ndarray:
    """phi (B, n) of the rule for M0 (B, n, n), the configured phi0 (n,) and rate_i = dt Gamma_i
    u'(0) / p_max (n,): the numpy oracle of the compiled laws' per-tick rule (module docstring)."""
    phi = np.broadcast_to(phi0, (len(M0), len(phi0))).astype(float)
    if mode == RULE_OFF:
        return phi
    inv = np.linalg.inv(M0)
    uniform = np.maximum(phi, np.linalg.norm(inv, ord=2, axis=(-2, -1))[:, None] * rate)
    if mode == RULE_UNIFORM:
        return uniform
    rows = np.maximum(phi, np.abs(inv).sum(axis=-1) * rate)
    cost = lambda x: np.log(x / phi).sum(axis=-1)          # noqa: E731
    return np.where((cost(rows) < cost(uniform))[:, None], rows, uniform)
