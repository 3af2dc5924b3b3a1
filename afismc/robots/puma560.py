"""What a controller believes about the PUMA 560: rigid-body dynamics from the DH table.

Independent of MuJoCo: recursive Newton-Euler (Luh, Walker & Paul; the form of Corke's
``rne_dh``) over the standard DH table and the consensus parameter set (:class:`Puma560Params`,
the values as published, link 3's invalid inertia included: the recursion does not care).  The
tests check MuJoCo's M(q), bias forces and gravity against it to 1e-9 for both weldings.

Welding matches the plant's: welded joints sit at their weld angles with zero velocity and
acceleration; the belief's joints are the others, in order.  Three beliefs:

* ``nominal``: links + motor inertia (Jm G^2 on the diagonal of M) + viscous friction (B G^2 dq
  in N), i.e. everything the plant has by default;
* ``no_friction``: links + motor inertia; omitting friction is a real model error;
* ``rigid``: the links alone.

Vectorised over a batch: q, dq of shape (B, n_active); compiled (numba), row by row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afismc.jit import numba
from afismc.robots.beliefs import BeliefKernels
from afismc.robots.robot import MODELS_DIR, Robot

HALF_PI = np.pi / 2


@dataclass(frozen=True)
class Puma560Params:
    """The consensus PUMA 560 set (Corke & Armstrong-Helouvry 1994), SI units, standard DH."""
    d_m: tuple = (0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0)
    a_m: tuple = (0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0)
    alpha_rad: tuple = (HALF_PI, 0.0, -HALF_PI, HALF_PI, -HALF_PI, 0.0)
    mass_kg: tuple = (0.0, 17.4, 4.8, 0.82, 0.34, 0.09)
    #: centre of mass in frame j, m
    com_m: tuple = ((0.0, 0.0, 0.0), (-0.3638, 0.006, 0.2275), (-0.0203, -0.0141, 0.070),
                    (0.0, 0.019, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.032))
    #: Ixx, Iyy, Izz about the centre of mass in frame-j axes (products zero), kg m^2
    inertia_kg_m2: tuple = ((0.0, 0.35, 0.0), (0.13, 0.524, 0.539), (0.066, 0.086, 0.0125),
                            (1.8e-3, 1.3e-3, 1.8e-3), (0.3e-3, 0.4e-3, 0.3e-3), (0.15e-3, 0.15e-3, 0.04e-3))
    motor_inertia_kg_m2: tuple = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)      # Jm, motor side
    gear_ratio: tuple = (-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686)      # G
    viscous_motor_nm_s_per_rad: tuple = (1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6)  # B
    gravity_m_s2: float = 9.81
    base_height_m: float = 0.6718            # frame 0 above the floor (the pedestal)
    tool_m: tuple = (0.0, 0.0, 0.1)          # the tool point in frame 6

    def armature_kg_m2(self) -> np.ndarray:
        """Jm G^2 per joint (link side), kg m^2."""
        return np.array(self.motor_inertia_kg_m2) * np.array(self.gear_ratio) ** 2

    def damping_nm_s_per_rad(self) -> np.ndarray:
        """B G^2 per joint (link side), N m s/rad."""
        return np.array(self.viscous_motor_nm_s_per_rad) * np.array(self.gear_ratio) ** 2


class Puma560Belief:
    """The RNEA model of :class:`Puma560Params`, welded like the plant (see the module docstring).

    Not thread-safe: its compiled terms write their work space into the belief's own array (one
    instance per thread, as a study builds them)."""

    def __init__(self, name: str = "nominal", weld: tuple[str, ...] = (), weld_rad: tuple[float, ...] = (),
                 params: Puma560Params = Puma560Params()):
        if name not in ("nominal", "no_friction", "rigid"):
            raise ValueError(f"unknown PUMA 560 belief {name!r}")
        self.name = name
        self.params = params
        joints = [f"j{i + 1}" for i in range(6)]
        self.q_fixed = np.zeros(6)
        active = np.ones(6, dtype=bool)
        for jn, angle in zip(weld, weld_rad):
            i = joints.index(jn)
            active[i] = False
            self.q_fixed[i] = angle
        self.active = np.flatnonzero(active)
        self.n_joints = len(self.active)
        p = params
        # per link: d, a, alpha, m, r (3), Ixx, Iyy, Izz
        self._links = np.array([[p.d_m[j], p.a_m[j], p.alpha_rad[j], p.mass_kg[j], *p.com_m[j], *p.inertia_kg_m2[j]]
                                for j in range(6)], dtype=float)
        self._arm = p.armature_kg_m2()[self.active] if name != "rigid" else np.zeros(self.n_joints)
        self._damp = p.damping_nm_s_per_rad()[self.active] if name == "nominal" else np.zeros(self.n_joints)
        self._grav = float(p.gravity_m_s2)
        # packed for the compiled kernel: links (6 x 10), fixed angles (6), armature (n), damping (n), g,
        # the frames (_FRAMES floats: what of them no active joint moves, computed once here), then the
        # work space of _terms (_WORK floats: written by every call, carrying nothing)
        frames = np.zeros(_FRAMES)
        _frames_once(self._links, self.q_fixed, frames)
        self._packed = np.concatenate([self._links.ravel(), self.q_fixed, self._arm, self._damp, [self._grav],
                                       frames, np.zeros(_WORK)])

    # -- the Belief interface ---------------------------------------------------------------
    def _full(self, x: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        out = np.broadcast_to(fixed, x.shape[:-1] + (6,)).copy()
        out[..., self.active] = x
        return out

    def _rows(self, q, dq):
        q = np.asarray(q, dtype=float)
        shape = q.shape[:-1]
        q2 = np.ascontiguousarray(q.reshape(-1, self.n_joints))
        dq2 = np.ascontiguousarray(np.broadcast_to(dq, q.shape).reshape(-1, self.n_joints)) if dq is not None \
            else np.zeros_like(q2)
        return shape, q2, dq2

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of the active joints, kg m^2, shape (..., n, n)."""
        shape, q2, dq2 = self._rows(q, None)
        M = np.empty((len(q2), self.n_joints, self.n_joints))
        N = np.empty((len(q2), self.n_joints))
        self.terms_into(q2, dq2, M, N)
        return M.reshape(shape + (self.n_joints, self.n_joints))

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """N(q, dq) = C(q, dq) dq + g(q) (+ B G^2 dq for ``nominal``), N m, shape (..., n)."""
        shape, q2, dq2 = self._rows(q, dq)
        N = np.empty((len(q2), self.n_joints))
        _rne_batch(self._links, self.active, self.q_fixed, q2, dq2, np.zeros_like(q2), self._grav, N)
        return (N + self._damp * dq2).reshape(shape + (self.n_joints,))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q), N m, shape (..., n)."""
        shape, q2, dq2 = self._rows(q, None)
        N = np.empty((len(q2), self.n_joints))
        self.gravity_into(q2, N)
        return N.reshape(shape + (self.n_joints,))

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, dq) dq, N m, shape (..., n)."""
        shape, q2, dq2 = self._rows(q, dq)
        N = np.empty((len(q2), self.n_joints))
        _rne_batch(self._links, self.active, self.q_fixed, q2, dq2, np.zeros_like(q2), 0.0, N)
        return N.reshape(shape + (self.n_joints,))

    def friction(self, dq: np.ndarray) -> np.ndarray:
        """The viscous friction torque the belief includes in ``bias``, N m."""
        return self._damp * np.asarray(dq, dtype=float)

    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None:
        """M(q) into M (B, n, n) and N(q, dq) into N (B, n): compiled, one call for the batch."""
        _terms_packed(self._packed, self.active, q, dq, M, N)

    def gravity_into(self, q: np.ndarray, g: np.ndarray) -> None:
        """g(q) into g (B, n) for q (B, n): compiled, one call for the batch."""
        _gravity_packed(self._packed, self.active, q, g)

    def kernels(self) -> BeliefKernels:
        """The compiled calls of :meth:`terms_into` and :meth:`gravity_into` with their parameters."""
        return BeliefKernels(_terms_packed, _gravity_packed, self._packed, self.active)

    # -- kinematics -------------------------------------------------------------------------
    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """World position of the tool point (m, shape (..., 3)) for active joint angles q."""
        return forward_tool(self._full(q, self.q_fixed), self.params)


def forward_tool(q6: np.ndarray, params: Puma560Params = Puma560Params()) -> np.ndarray:
    """Tool point in the world (base at ``base_height_m`` above the floor), m, shape (..., 3)."""
    q6 = np.asarray(q6, dtype=float)
    shape = q6.shape[:-1]
    q2 = q6.reshape(-1, 6)
    B = len(q2)
    R = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
    p = np.zeros((B, 3))
    p[:, 2] = params.base_height_m
    for j in range(6):
        th = q2[:, j]
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(params.alpha_rad[j]), np.sin(params.alpha_rad[j])
        A = np.zeros((B, 3, 3))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = ct, -st * ca, st * sa
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = st, ct * ca, -ct * sa
        A[:, 2, 1], A[:, 2, 2] = sa, ca
        t = np.stack([params.a_m[j] * ct, params.a_m[j] * st, np.full(B, params.d_m[j])], axis=-1)
        p = p + np.einsum("bij,bj->bi", R, t)
        R = np.einsum("bij,bjk->bik", R, A)
    tool = p + np.einsum("bij,j->bi", R, np.asarray(params.tool_m))
    return tool.reshape(shape + (3,))


# --- the recursion (compiled) ----------------------------------------------------------------

@numba.njit(cache=True, nogil=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True, nogil=True)
def _workspace(n):
    """The arrays one RNEA pass reads and writes: frames R (n, 3, 3) and p* (n, 3), link forces
    and moments (n, 3) each, and 16 three-vectors (see :func:`_pass`); allocated once per call."""
    return np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((16, 3))


@numba.njit(cache=True, nogil=True)
def _frames(links, q, Rs, pstar):
    """Each link's frame at q: R = Rz(q) Rx(alpha) (frame j-1 <- frame j) and p* (standard DH)."""
    for j in range(links.shape[0]):
        d, a, alpha = links[j, 0], links[j, 1], links[j, 2]
        ct, st = np.cos(q[j]), np.sin(q[j])
        ca, sa = np.cos(alpha), np.sin(alpha)
        R = Rs[j]
        R[0, 0], R[0, 1], R[0, 2] = ct, -st * ca, st * sa
        R[1, 0], R[1, 1], R[1, 2] = st, ct * ca, -ct * sa
        R[2, 0], R[2, 1], R[2, 2] = 0.0, sa, ca
        ps = pstar[j]
        ps[0], ps[1], ps[2] = a, d * sa, d * ca


#: floats of the frames :func:`_terms` keeps between calls: R (6 x 3 x 3), p* (6 x 3), cos and sin
#: of each link's alpha (6 each)
_FRAMES = 54 + 18 + 12


@numba.njit(cache=True, nogil=True)
def _frames_once(links, q6, frames):
    """``frames`` (:data:`_FRAMES` floats) for :func:`_terms`: :func:`_frames` at ``q6`` (the
    welded joints' angles; the active joints' rotations are written again at every call by
    :func:`_active_frames`), then cos and sin of each link's alpha."""
    _frames(links, q6, frames[:54].reshape((6, 3, 3)), frames[54:72].reshape((6, 3)))
    for j in range(links.shape[0]):
        frames[72 + j] = np.cos(links[j, 2])
        frames[78 + j] = np.sin(links[j, 2])


@numba.njit(cache=True, nogil=True, inline="always")
def _active_frames(active, q, Rs, ca, sa):
    """The rotations of the active joints at angles ``q`` (n,), written as :func:`_frames` writes
    them (the same expressions, so the same bits); p*, a welded joint's rotation and R's third row
    do not depend on q and stay as :func:`_frames_once` wrote them."""
    for k in range(active.shape[0]):
        j = active[k]
        ct, st = np.cos(q[k]), np.sin(q[k])
        R = Rs[j]
        R[0, 0], R[0, 1], R[0, 2] = ct, -st * ca[j], st * sa[j]
        R[1, 0], R[1, 1], R[1, 2] = st, ct * ca[j], -ct * sa[j]


@numba.njit(cache=True, nogil=True)
def _pass(links, Rs, pstar, dq, ddq, grav, tau, F, Nm, v):
    """Joint torques of the full 6-link chain in the frames of :func:`_frames` (RNEA, frame-j
    coordinates); no allocation: the three-vectors are rows of ``v``."""
    n = links.shape[0]
    w, wd, vd, tmp, tmp2, z0w, w2, vprev = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
    wxwxp, Iw, wxIw = v[8], v[9], v[10]
    for i in range(3):
        w[i] = 0.0
        wd[i] = 0.0
    vd[0], vd[1], vd[2] = 0.0, 0.0, grav      # the base accelerates up at g: gravity on every link
    for j in range(n):
        m = links[j, 3]
        R = Rs[j]
        ps = pstar[j]
        # wd_j = R^T (wd + z0 ddq + w x z0 dq);  w_j = R^T (w + z0 dq)
        z0w[0], z0w[1], z0w[2] = 0.0, 0.0, dq[j]
        _cross(w, z0w, tmp)
        for i in range(3):
            tmp[i] += wd[i]
        tmp[2] += ddq[j]
        for i in range(3):
            wd[i] = R[0, i] * tmp[0] + R[1, i] * tmp[1] + R[2, i] * tmp[2]
        w2[0], w2[1], w2[2] = w[0], w[1], w[2] + dq[j]
        for i in range(3):
            w[i] = R[0, i] * w2[0] + R[1, i] * w2[1] + R[2, i] * w2[2]
        # vd_j = wd x p* + w x (w x p*) + R^T vd
        for i in range(3):
            vprev[i] = R[0, i] * vd[0] + R[1, i] * vd[1] + R[2, i] * vd[2]
        _cross(wd, ps, tmp)
        _cross(w, ps, tmp2)
        _cross(w, tmp2, wxwxp)
        for i in range(3):
            vd[i] = tmp[i] + wxwxp[i] + vprev[i]
        # centre-of-mass acceleration, force and moment
        r = links[j, 4:7]
        _cross(wd, r, tmp)
        _cross(w, r, tmp2)
        _cross(w, tmp2, wxwxp)
        Iw[0], Iw[1], Iw[2] = links[j, 7] * w[0], links[j, 8] * w[1], links[j, 9] * w[2]
        _cross(w, Iw, wxIw)
        for i in range(3):
            F[j, i] = m * (tmp[i] + wxwxp[i] + vd[i])
            Nm[j, i] = links[j, 7 + i] * wd[i] + wxIw[i]
    _backward(links, Rs, pstar, tau, F, Nm, v, 0)


@numba.njit(cache=True, nogil=True)
def _rne(links, q, dq, ddq, grav, tau):
    """Joint torques of the full 6-link chain (RNEA, standard DH, frame-j coordinates)."""
    Rs, pstar, F, Nm, v = _workspace(links.shape[0])
    _frames(links, q, Rs, pstar)
    _pass(links, Rs, pstar, dq, ddq, grav, tau, F, Nm, v)


@numba.njit(cache=True, nogil=True, inline="always")
def _expand(active, fixed, row, out):
    """The full 6-vector: ``fixed`` for the welded joints, ``row`` for the active ones."""
    for i in range(6):
        out[i] = fixed[i]
    for k in range(active.shape[0]):
        out[active[k]] = row[k]


@numba.njit(cache=True, nogil=True)
def _rne_batch(links, active, q_fixed, q, dq, ddq, grav, out):
    """RNEA torques of the active joints for each row of q, dq, ddq (B, n_active)."""
    q6 = np.empty(6)
    dq6 = np.empty(6)
    ddq6 = np.empty(6)
    zero6 = np.zeros(6)
    tau = np.empty(6)
    Rs, pstar, F, Nm, v = _workspace(links.shape[0])
    for r in range(q.shape[0]):
        _expand(active, q_fixed, q[r], q6)
        _expand(active, zero6, dq[r], dq6)
        _expand(active, zero6, ddq[r], ddq6)
        _frames(links, q6, Rs, pstar)
        _pass(links, Rs, pstar, dq6, ddq6, grav, tau, F, Nm, v)
        for k in range(active.shape[0]):
            out[r, k] = tau[active[k]]


@numba.njit(cache=True, nogil=True)
def _pass_acceleration(links, Rs, pstar, ddq, tau, F, Nm, v, first):
    """:func:`_pass` at zero velocity and no gravity (a column of M), ``ddq`` zero before link
    ``first``: every term it drops is zero there (the angular velocity stays 0; the links before
    ``first`` neither move nor load the chain), so the torques of the joints from ``first`` on are
    :func:`_pass`'s (to the sign of a zero); the others are not computed (:func:`_backward`)."""
    n = links.shape[0]
    wd, vd, tmp, vprev = v[1], v[2], v[3], v[7]
    for i in range(3):
        wd[i] = 0.0
        vd[i] = 0.0
    for j in range(first):
        for i in range(3):
            F[j, i] = 0.0
            Nm[j, i] = 0.0
    for j in range(first, n):
        m = links[j, 3]
        R = Rs[j]
        ps = pstar[j]
        for i in range(3):                                   # wd_j = R^T (wd + z0 ddq)
            tmp[i] = wd[i]
        tmp[2] += ddq[j]
        for i in range(3):
            wd[i] = R[0, i] * tmp[0] + R[1, i] * tmp[1] + R[2, i] * tmp[2]
        for i in range(3):                                   # vd_j = wd x p* + R^T vd
            vprev[i] = R[0, i] * vd[0] + R[1, i] * vd[1] + R[2, i] * vd[2]
        _cross(wd, ps, tmp)
        for i in range(3):
            vd[i] = tmp[i] + vprev[i]
        r = links[j, 4:7]
        _cross(wd, r, tmp)
        for i in range(3):
            F[j, i] = m * (tmp[i] + vd[i])
            Nm[j, i] = links[j, 7 + i] * wd[i]
    _backward(links, Rs, pstar, tau, F, Nm, v, first)


@numba.njit(cache=True, nogil=True, inline="always")
def _backward(links, Rs, pstar, tau, F, Nm, v, first):
    """The RNEA's backward recursion from the links' forces F and moments Nm: the joint torques
    ``tau`` of the joints from ``first`` on (0: every joint).  A column of M needs no more: the
    links before its accelerated joint carry no load of their own, and the torques there are the
    column's entries above the diagonal, which :func:`_terms` takes from the rows below it
    (M is symmetric)."""
    n = links.shape[0]
    tmp, tmp2 = v[3], v[4]
    f, nn, Rf, Rn, pr = v[11], v[12], v[13], v[14], v[15]
    for i in range(3):
        f[i] = 0.0
        nn[i] = 0.0
    for j in range(n - 1, first - 1, -1):
        ps = pstar[j]
        r = links[j, 4:7]
        if j < n - 1:
            R = Rs[j + 1]
            for i in range(3):
                Rf[i] = R[i, 0] * f[0] + R[i, 1] * f[1] + R[i, 2] * f[2]
            for i in range(3):
                Rn[i] = R[i, 0] * nn[0] + R[i, 1] * nn[1] + R[i, 2] * nn[2]
        else:
            for i in range(3):
                Rf[i] = f[i]
                Rn[i] = nn[i]
        _cross(ps, Rf, tmp)
        pr[0], pr[1], pr[2] = ps[0] + r[0], ps[1] + r[1], ps[2] + r[2]
        _cross(pr, F[j], tmp2)
        for i in range(3):
            nn[i] = Rn[i] + tmp[i] + tmp2[i] + Nm[j, i]
            f[i] = Rf[i] + F[j, i]
        # tau_j = n_j . (R_j^T z0): z_{j-1} in frame j is the third row of R_j
        R = Rs[j]
        tau[j] = nn[0] * R[2, 0] + nn[1] * R[2, 1] + nn[2] * R[2, 2]


#: floats of :func:`_terms`'s work space: forces, moments (6 x 3 each), 16 three-vectors, and four
#: 6-vectors
_WORK = 2 * 18 + 48 + 4 * 6


@numba.njit(cache=True, nogil=True)
def _terms(links, active, arm, damp, grav, q, dq, M, N, frames, work):
    """M (with motor inertia) and N = C dq + g (+ friction) of the active joints, row by row: one
    RNEA pass for N and one per column of M (unit acceleration, no velocity, no gravity:
    :func:`_pass_acceleration`; its entries on and below the diagonal, the rest mirrored, so M is
    symmetric to the bit), all in the frames of the row's q, computed once: ``frames``
    (:func:`_frames_once`) keeps what does not move, and only the active joints' rotations are
    written (:func:`_active_frames`; the same bits as :func:`_frames` of the whole chain, 0.08 us a
    row less on the full arm, 0.15 with the wrist welded, measured).  (The welded joints' angles are
    in ``frames``: their rotations never change.)  ``work`` (:data:`_WORK` floats) holds every other intermediate:
    nothing is allocated."""
    n = active.shape[0]
    Rs = frames[:54].reshape((6, 3, 3))
    pstar = frames[54:72].reshape((6, 3))
    ca, sa = frames[72:78], frames[78:84]
    F = work[:18].reshape((6, 3))
    Nm = work[18:36].reshape((6, 3))
    v = work[36:84].reshape((16, 3))
    dq6, ddq6, zero6, tau = work[84:90], work[90:96], work[96:102], work[102:108]
    for i in range(6):
        zero6[i] = 0.0
    for r in range(q.shape[0]):
        _expand(active, zero6, dq[r], dq6)
        _active_frames(active, q[r], Rs, ca, sa)
        _pass(links, Rs, pstar, dq6, zero6, grav, tau, F, Nm, v)
        for k in range(n):
            N[r, k] = tau[active[k]] + damp[k] * dq[r, k]
        for c in range(n):
            for i in range(6):
                ddq6[i] = 0.0
            ddq6[active[c]] = 1.0
            _pass_acceleration(links, Rs, pstar, ddq6, tau, F, Nm, v, active[c])
            for k in range(c):                               # above the diagonal: M is symmetric
                M[r, k, c] = M[r, c, k]
            for k in range(c, n):
                M[r, k, c] = tau[active[k]]
            M[r, c, c] += arm[c]


@numba.njit(cache=True, nogil=True, inline="always")
def _terms_packed(pf, active, q, dq, M, N):
    """:func:`_terms` with its parameters (and work space) packed as ``Puma560Belief._packed`` is."""
    n = active.shape[0]
    links = pf[:60].reshape((6, 10))
    end = 67 + 2 * n
    _terms(links, active, pf[66:66 + n], pf[66 + n:66 + 2 * n], pf[66 + 2 * n], q, dq, M, N,
           pf[end:end + _FRAMES], pf[end + _FRAMES:end + _FRAMES + _WORK])


@numba.njit(cache=True, nogil=True, inline="always")
def _gravity_packed(pf, active, q, g):
    """g(q) of the active joints, row by row (RNEA at zero velocity and acceleration)."""
    n = active.shape[0]
    links = pf[:60].reshape((6, 10))
    zero = np.zeros((q.shape[0], n))
    _rne_batch(links, active, pf[60:66], q, zero, zero, pf[66 + 2 * n], g)


#: the PUMA 560 of Corke and Armstrong-Hélouvry (ICRA 1994; thesis §4.2 uses it, models/puma560.xml)
ROBOT = Robot(name="puma560", mjcf_path=MODELS_DIR / "puma560.xml", joints=tuple(f"j{i}" for i in range(1, 7)),
              actuators=tuple(f"m{i}" for i in range(1, 7)), links=tuple(f"link{i}" for i in range(1, 7)),
              site="tool", beliefs={name: (lambda weld, weld_rad, name=name: Puma560Belief(name, weld, weld_rad))
                                    for name in ("nominal", "no_friction", "rigid")},
              tool_position=lambda weld, weld_rad: Puma560Belief("rigid", weld, weld_rad).tool_position,
              default_belief="nominal")
