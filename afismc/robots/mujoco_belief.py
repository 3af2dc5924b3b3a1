"""The belief ``"mujoco"``: a second MuJoCo model of the arm, evaluated inside the compiled tick.

Any robot has it, including an arm read from its MJCF alone: the controller's M(q) and
N(q, dq) = C(q, dq) dq + g(q) come from MuJoCo's own algorithms on a model of its own (never the
plant's ``MjData``), called through MuJoCo's C API from compiled code (:mod:`afismc.robots.mjc`):

* M(q): ``mj_kinematics``, ``mj_comPos``, ``mj_makeM`` (composite rigid bodies, plus the joints'
  armature), ``mj_fullM``;
* N(q, dq): ``mj_comVel`` and ``mj_rne`` with ``flg_acc = 0``, minus ``qfrc_passive`` (joint
  damping and springs, ``mj_passive``) when ``friction`` is on; dry friction (``frictionloss``) is
  a constraint in MuJoCo, not a force of the state, and no belief models it;
* g(q): the same at dq = 0, without passive forces.

The model is made wrong on purpose by :class:`MujocoBeliefOptions`: another MJCF of the same
joints (``mjcf``), mass and inertia scales per link, joint friction and armature on or off.  It
is welded like the plant (same joints, same angles).  Tested against the analytic beliefs (the
planar arm's corrected model, the PUMA's Newton-Euler model) and against Pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from afismc.config import param
from afismc.errors import ConfigError
from afismc.jit import numba
from afismc.robots.beliefs import BeliefKernels
from afismc.robots.mjc import (
    callbacks_off,
    memcpy,
    mj_comPos,
    mj_comVel,
    mj_fullM,
    mj_kinematics,
    mj_makeM,
    mj_passive,
    mj_rne,
    mj_step1,
)
from afismc.robots.robot import Robot, build_spec, robot_from_mjcf


@dataclass(frozen=True)
class MujocoBeliefOptions:
    """How the controller's MuJoCo model differs from the plant's MJCF (the table ``belief_model``)."""
    mjcf: str | None = param(None, doc="another MJCF of the same joints (a path relative to the experiment "
                                       "file); None: the plant's own file")
    mass_scale: tuple[float, ...] = param((1.0,), gt=0.0, le=1e6,
                                          doc="factor on each link's mass, 1 (one, or one per link)")
    inertia_scale: tuple[float, ...] = param((1.0,), gt=0.0, le=1e6, doc="factor on each link's inertia, 1")
    friction: bool = param(True, doc="the file's viscous joint damping (and springs) in N(q, dq)")
    armature: bool = param(True, doc="the file's joint armature (rotor inertia, kg m^2) in M(q)")


class _Variant(NamedTuple):
    """The plant-option fields :func:`build_spec` reads, for the belief's own model."""
    mass_scale: tuple
    inertia_scale: tuple
    damping_nm_s_per_rad: tuple | None
    frictionloss_nm: tuple | None
    armature_kg_m2: tuple | None
    weld: tuple
    weld_rad: tuple
    timestep_s: None = None
    integrator: str = "file"


class MjBeliefView(NamedTuple):
    """What the compiled kernels read and write of the belief's model: its addresses, live
    arrays of its ``MjData`` and scratch arrays of its own (all resolved once)."""
    model_address: int
    data_address: int
    qpos: np.ndarray
    qvel: np.ndarray
    qfrc_passive: np.ndarray
    dense: np.ndarray             # (nv, nv) M, kg m^2
    bias: np.ndarray              # (nv,) N m
    q_address: np.ndarray         # (n,) the joints in qpos
    dq_address: np.ndarray        # (n,) the joints in qvel
    friction: bool
    zero: np.ndarray              # (n,) zeros: the dq of g(q), allocated once, not per tick


@numba.njit(cache=True, nogil=True)
def _set_state(v, q, dq):
    for i in range(q.shape[0]):
        v.qpos[v.q_address[i]] = q[i]
        v.qvel[v.dq_address[i]] = dq[i]


@numba.njit(cache=True, nogil=True, inline="always")
def _terms(v, unused, q, dq, M, N):
    """M(q) (B, n, n) and N(q, dq) (B, n), row by row, by MuJoCo's C functions."""
    m, d = v.model_address, v.data_address
    for r in range(q.shape[0]):
        _set_state(v, q[r], dq[r])
        mj_kinematics(m, d)
        _terms_of_poses(v, r, M, N)


@numba.njit(cache=True, nogil=True, inline="always")
def _terms_of_poses(v, r, M, N):
    """Row r of M and N from the belief's state and poses (set and computed before)."""
    m, d = v.model_address, v.data_address
    n = M.shape[1]
    mj_comPos(m, d)
    mj_makeM(m, d)
    mj_fullM(m, d, v.dense.ctypes.data)
    mj_comVel(m, d)
    mj_rne(m, d, 0, v.bias.ctypes.data)
    if v.friction:
        mj_passive(m, d)
    for i in range(n):
        a = v.dq_address[i]
        N[r, i] = v.bias[a] - v.qfrc_passive[a] if v.friction else v.bias[a]
        for j in range(n):
            M[r, i, j] = v.dense[a, v.dq_address[j]]


class SharedPosesView(NamedTuple):
    """What :func:`_shared_terms` reads and writes: the plant's addresses, the belief's view, and
    what to copy from the plant's ``MjData`` to the belief's: rows (destination address, source
    address, bytes) of qpos, qvel and the poses ``mj_kinematics`` computes (:data:`POSE_ARRAYS`)."""
    model_address: int
    data_address: int
    belief: MjBeliefView
    copies: np.ndarray


#: what ``mj_kinematics`` writes: the poses :func:`_shared_terms` copies from the plant to the belief
POSE_ARRAYS = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis", "geom_xpos", "geom_xmat",
               "site_xpos", "site_xmat")
#: every array :func:`_shared_terms` copies: the state, then the poses
SHARED_ARRAYS = ("qpos", "qvel") + POSE_ARRAYS


@numba.njit(cache=True, nogil=True, inline="always")
def _shared_terms(v, unused, q, dq, M, N):
    """M(q) (1, n, n) and N(q, dq) (1, n) of the belief at the plant's own state, the poses taken
    from the plant's ``mj_step1`` (``q``, ``dq`` are that state, unread; the tick then ends the
    step with ``mj_step2``): the belief computes only what its masses change."""
    mj_step1(v.model_address, v.data_address)
    c = v.copies
    for k in range(c.shape[0]):              # memcpy: 0.1 us for the UR5e's; a loop over a tuple of arrays, 1.2
        memcpy(c[k, 0], c[k, 1], c[k, 2])
    _terms_of_poses(v.belief, 0, M, N)


@numba.njit(cache=True, nogil=True, inline="always")
def _gravity(v, unused, q, g):
    """g(q) (B, n): N at dq = 0 without passive forces."""
    m, d = v.model_address, v.data_address
    for r in range(q.shape[0]):
        _set_state(v, q[r], v.zero)
        mj_kinematics(m, d)
        mj_comPos(m, d)
        mj_comVel(m, d)
        mj_rne(m, d, 0, v.bias.ctypes.data)
        for i in range(q.shape[1]):
            g[r, i] = v.bias[v.dq_address[i]]


class PlantTermsView(NamedTuple):
    """The plant's own arrays :func:`_plant_terms` reads (resolved once): its addresses, live
    ``qfrc_bias`` and ``qfrc_passive``, a scratch dense M and where its joints sit in qvel."""
    model_address: int
    data_address: int
    qfrc_bias: np.ndarray
    qfrc_passive: np.ndarray
    dense: np.ndarray             # (nv, nv) M, kg m^2
    dq_address: np.ndarray        # (n,)


@numba.njit(cache=True, nogil=True, inline="always")
def _plant_terms(v, unused, q, dq, M, N):
    """M(q) (1, n, n) and N(q, dq) (1, n) of the plant at its own state, by its ``mj_step1``
    (``q``, ``dq`` are that state, unread): the tick then ends the step with ``mj_step2``."""
    m, d = v.model_address, v.data_address
    mj_step1(m, d)
    mj_fullM(m, d, v.dense.ctypes.data)
    for i in range(M.shape[1]):
        a = v.dq_address[i]
        N[0, i] = v.qfrc_bias[a] - v.qfrc_passive[a]
        for j in range(M.shape[1]):
            M[0, i, j] = v.dense[a, v.dq_address[j]]


@numba.njit(cache=True, nogil=True, inline="always")
def _no_gravity(v, unused, q, g):
    """(never called: a law that reads g(q) alone is not given the plant's terms)"""
    g[:] = np.nan


class MujocoBelief:
    """The belief ``"mujoco"`` about ``robot`` welded at ``weld``/``weld_rad`` (see the module docstring).

    Not thread-safe: one instance per thread (a study builds one controller, with its belief,
    per worker thread)."""

    name = "mujoco"

    @callbacks_off()
    def __init__(self, robot: Robot, weld: tuple[str, ...], weld_rad: tuple[float, ...],
                 options: MujocoBeliefOptions = MujocoBeliefOptions()):
        self.options = options
        own = robot if options.mjcf is None else robot_from_mjcf(options.mjcf, key="belief_model.mjcf")
        if own.joints != robot.joints:
            raise ConfigError(f"belief_model.mjcf = {options.mjcf}: its joints {list(own.joints)} are not the "
                              f"plant's {list(robot.joints)}; allowed: a model of the same joints, in the same order")
        n = len(own.joints)
        zeros = (0.0,) * n
        variant = _Variant(options.mass_scale, options.inertia_scale, None if options.friction else zeros,
                           None if options.friction else zeros, None if options.armature else zeros,
                           tuple(weld), tuple(weld_rad))
        try:
            self.model = build_spec(own, variant).compile()
        except ValueError as exc:
            raise ConfigError(f"belief_model: MuJoCo cannot compile the belief's model of {own.name}: {exc}") from None
        self.data = mujoco.MjData(self.model)
        self.source = Path(own.mjcf_path)
        m = self.model
        active = [j for j in own.joints if j not in weld]
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in active]
        self.n_joints = len(active)
        d = self.data
        self._view = MjBeliefView(m._address, d._address, d.qpos, d.qvel, d.qfrc_passive, np.zeros((m.nv, m.nv)),
                                  np.zeros(m.nv), np.array([m.jnt_qposadr[j] for j in jid], dtype=np.int64),
                                  np.array([m.jnt_dofadr[j] for j in jid], dtype=np.int64), bool(options.friction),
                                  np.zeros(len(jid)))
        self._ints = np.zeros(1, dtype=np.int64)

    # -- the Belief interface ---------------------------------------------------------------
    def kernels(self) -> BeliefKernels:
        return BeliefKernels(_terms, _gravity, self._view, self._ints)

    @callbacks_off()
    def fused_kernels(self, plant) -> BeliefKernels | None:
        """Kernels that read M and N of the plant's own model at its own state (its ``mj_step1``,
        :data:`afismc.sim.kernel.MODEL_PLANT_STEP1`) instead of this belief's model, where that gives
        the same numbers: the plant's integrator splits into ``mj_step1``/``mj_step2`` (not RK4), its
        only degrees of freedom are this belief's joints, and at four states (q0 and three draws
        around it) its M and N equal this belief's to the bit; else None.  The caller gives them only
        to a run whose controller sees the plant's true state (no noise, counts or estimated speed)
        and reads M0 and N0.  Saves the second model's kinematics, M and RNE, and the tick's own
        kinematics (measured on the UR5e: about a third of its overhead over ``mj_step``).

        Where the numbers differ but only because this belief's masses do (the plant's own file
        under +20 %, say), the kernels take the poses of the plant's ``mj_step1`` into this belief's
        model and compute only what its masses change (:func:`_shared_terms`): the same check, at
        the same four states, against this belief's own kernels, decides."""
        m = plant.model
        n = self.n_joints
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 or m.nq != n or m.nv != n or plant.n_joints != n:
            return None
        data = mujoco.MjData(m)
        q0 = plant.joint_angles()
        rng = np.random.default_rng(0)
        states = [(q0, np.zeros(n))] + [(q0 + rng.normal(0.0, 0.3, n), rng.normal(0.0, 1.0, n)) for _ in range(3)]
        pv = plant.kernel_view()
        dq_address = pv.dq_address
        view = PlantTermsView(m._address, data._address, data.qfrc_bias, data.qfrc_passive, np.zeros((m.nv, m.nv)),
                              dq_address)
        if self._same_at(data, pv, states, _plant_terms, view):
            d = plant.data
            live = PlantTermsView(m._address, d._address, d.qfrc_bias, d.qfrc_passive, np.zeros((m.nv, m.nv)),
                                  dq_address)
            return BeliefKernels(_plant_terms, _no_gravity, live, self._ints)
        # the plant's poses, this belief's masses: every copied array of the same size in both (the
        # copy is a memcpy of the plant's bytes)
        if any(getattr(self.data, a).nbytes != getattr(data, a).nbytes for a in SHARED_ARRAYS):
            return None
        if self._same_at(data, pv, states, _shared_terms, self._shared_view(m, data)):
            return BeliefKernels(_shared_terms, _no_gravity, self._shared_view(m, plant.data), self._ints)
        return None

    def _shared_view(self, model, data) -> SharedPosesView:
        """The :func:`_shared_terms` view of the plant's ``model``/``data`` and this belief."""
        copies = np.array([(getattr(self.data, a).ctypes.data, getattr(data, a).ctypes.data, getattr(data, a).nbytes)
                           for a in SHARED_ARRAYS if getattr(data, a).nbytes > 0], dtype=np.int64)
        return SharedPosesView(model._address, data._address, self._view, copies)

    def _same_at(self, data, pv, states, kernel, view) -> bool:
        """Whether ``kernel`` on the plant's ``data`` gives this belief's own M and N, to the bit, at
        every one of ``states`` ((q, dq) pairs)."""
        n = self.n_joints
        for q, dq in states:
            data.qpos[pv.q_address] = q
            data.qvel[pv.dq_address] = dq
            M, N = np.empty((1, n, n)), np.empty((1, n))
            kernel(view, self._ints, q[None], dq[None], M, N)
            M_own, N_own = self._both(q, dq)
            if not (np.array_equal(M[0], M_own) and np.array_equal(N[0], N_own)):
                return False
        return True

    def _rows(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1] != self.n_joints:
            raise ValueError(f"belief mujoco: expected (..., {self.n_joints}) joint values, got {x.shape}")
        return np.ascontiguousarray(x.reshape(-1, self.n_joints))

    @callbacks_off()
    def _both(self, q, dq):
        q2 = self._rows(q)
        dq2 = self._rows(np.broadcast_to(dq, np.shape(q)))
        M = np.empty((len(q2), self.n_joints, self.n_joints))
        N = np.empty((len(q2), self.n_joints))
        _terms(self._view, self._ints, q2, dq2, M, N)
        shape = np.shape(q)[:-1]
        return M.reshape(shape + M.shape[1:]), N.reshape(shape + (self.n_joints,))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), kg m^2, (..., n, n)."""
        return self._both(q, 0.0)[0]

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """N(q, dq) = C(q, dq) dq + g(q) (+ damping dq with friction), N m, (..., n)."""
        return self._both(q, dq)[1]

    @callbacks_off()
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q), N m, (..., n)."""
        q2 = self._rows(q)
        g = np.empty_like(q2)
        _gravity(self._view, self._ints, q2, g)
        return g.reshape(np.shape(q))

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """c(q, dq) = N(q, dq) - g(q), N m (with friction: damping included)."""
        return self.bias(q, dq) - self.gravity(q)

    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None:
        _terms(self._view, self._ints, q, dq, M, N)

    def gravity_into(self, q: np.ndarray, g: np.ndarray) -> None:
        _gravity(self._view, self._ints, q, g)
