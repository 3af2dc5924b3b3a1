"""The true plant: a MuJoCo model of an arm, built from its MJCF with variants applied by MjSpec.

Controllers never read MuJoCo's dynamics; they see only joint angles and velocities.  The plant
exposes named accessors, resolved once at construction:

======  ===========  =========  ==========================================
index   MJCF joint   actuator   units
======  ===========  =========  ==========================================
0       j1           m1         angle rad, velocity rad/s, torque N m
1       j2           m2         angle rad, velocity rad/s, torque N m
2       j3           m3         angle rad, velocity rad/s, torque N m
======  ===========  =========  ==========================================

(for ``planar3``; ``puma560`` has j1..j6 / m1..m6, minus the welded ones; every model lists
its joints in its MJCF and in its :class:`~afismc.robots.Robot` record).

Welding (``PlantOptions.weld``): each named joint is removed with ``MjSpec`` and its body fixed at
the given angle (the body's frame turned about the joint axis), and the joint's actuator removed;
the remaining joints keep their order.  This is exact (no constraint, no play).

Timing: ``control_period_s = timestep_s * n_substeps``; a control period that is not an integer
number of physics steps is an error.  :meth:`Plant.step` holds one torque for one control period.
After it, ``qpos``/``qvel`` are current; derived quantities (site positions, body poses, mass
matrix, bias forces), which ``mj_step`` leaves one step stale, are recomputed on demand by the
accessors (``mj_kinematics`` or ``mj_forward``), so every accessor returns the state at ``time_s``.

Divergence (MuJoCo's bad-acceleration/position/velocity/control warnings, a non-finite state, or a joint
speed beyond ``PlantOptions.max_joint_speed_rad_s``) raises :class:`DivergenceError` naming the
time and the joint.  MuJoCo's autoreset is disabled in every model (whatever its MJCF says), so
nothing is reset silently.

Compiled code steps the plant through :meth:`Plant.kernel_view` (the MuJoCo arrays and addresses it
may touch, resolved once) and hands back to :meth:`Plant.check` (the divergence diagnosis) and
:meth:`Plant.invalidate_derived` (the accessors recompute what stepping made stale).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import mujoco
import numpy as np

from afismc.config import param
from afismc.errors import ConfigError
from afismc.robots import build_spec, robot_of
from afismc.robots.mjc import callbacks_off
from afismc.signals import DQ_RAD_S, Q_RAD

#: physics steps per control tick at most (more is a run that never ends: 1e-9 s steps, say)
MAX_SUBSTEPS = 10_000


def _as_index(idx: np.ndarray):
    """``idx`` as a slice when it is a contiguous rising range (indexing then gives views)."""
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class DivergenceError(RuntimeError):
    """The simulation left the physically meaningful region; raised instead of resetting."""

    def __init__(self, message: str, time_s: float, joint: str | None):
        super().__init__(message)
        self.time_s = time_s
        self.joint = joint


@dataclass(frozen=True)
class PlantOptions:
    """What the true plant is: model, integration and per-joint/per-link variants.

    Per-joint and per-link tuples take one value (applied to all) or one per joint/link.
    """

    model: str = param("planar3", doc="a registered robot (planar3, puma560); not given beside plant.mjcf or "
                                      "plant.urdf")
    mjcf: str | None = param(None, doc="your arm's MJCF, a path relative to the experiment file (its hinge "
                                       "or slide joints, one motor each); None: the registered plant.model")
    urdf: str | None = param(None, doc="your arm's URDF, a path relative to the experiment file: MuJoCo compiles "
                                       "it with a torque motor per joint at its <limit effort> (N m), a site at "
                                       "each link's origin named as the link, a 1 ms timestep; not beside "
                                       "plant.mjcf")
    actuators: Literal["file", "torque"] = param(
        "file", doc="plant.mjcf's actuators: file as written (torque motors only); torque: position and velocity "
                    "servos become torque motors at their forcerange (or their joint's actuatorfrcrange), N m")
    tool_site: str | None = param(None, doc="the site that is the arm's tool point (plant.mjcf, plant.urdf: a "
                                            "link's name); None: no tool point (Cartesian references and metrics "
                                            "need one)")
    timestep_s: float | None = param(None, gt=0.0, le=0.1,
                                     doc="physics step in s; None keeps the MJCF's value")
    integrator: Literal["RK4", "Euler", "implicit", "implicitfast", "file"] = param(
        "file", doc="MuJoCo's integrator; file keeps the MJCF's")
    mass_scale: tuple[float, ...] = param((1.0,), gt=0.0, le=1e6, doc="factor on each link's mass (1)")
    inertia_scale: tuple[float, ...] = param((1.0,), gt=0.0, le=1e6, doc="factor on each link's inertia (1)")
    damping_nm_s_per_rad: tuple[float, ...] | None = param(
        None, ge=0.0, doc="viscous joint friction, per joint of the full model; None keeps the MJCF's")
    frictionloss_nm: tuple[float, ...] | None = param(
        None, ge=0.0, doc="Coulomb (dry) joint friction, N m; None keeps the MJCF's")
    armature_kg_m2: tuple[float, ...] | None = param(
        None, ge=0.0, doc="rotor inertia added at each joint, kg m^2; None keeps the MJCF's")
    max_joint_speed_rad_s: float = param(100.0, gt=0.0, doc="a faster joint is a divergence, rad/s")
    weld: tuple[str, ...] = param((), empty_ok=True, doc="joints removed and fixed at weld_rad (their bodies stay)")
    weld_rad: tuple[float, ...] = param((), empty_ok=True, doc="the angle of each welded joint, rad")


_BAD_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                 mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADCTRL)


def lean(model: mujoco.MjModel) -> mujoco.MjModel:
    """The model with MuJoCo's work that cannot change its motion switched off (exact, tested).

    Energy is a diagnostic computed after the dynamics (:meth:`Plant.energy_j` computes it on
    demand); the constraint stage is skipped only when the model has nothing it could act on (no
    contacts, equalities, limits or dry friction).
    """
    model.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    no_contacts = bool(model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT) or model.ngeom == 0
    if (no_contacts and model.neq == 0 and not model.jnt_limited.any() and not model.tendon_limited.any()
            and not model.dof_frictionloss.any() and not model.tendon_frictionloss.any()):
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return model


class PlantView(NamedTuple):
    """What compiled code may read and write of one plant: MuJoCo's live arrays and addresses.

    ``model_address``/``data_address`` are the ``mjModel*``/``mjData*`` for MuJoCo's C functions;
    ``q_address``, ``dq_address`` and ``actuator`` index the plant's joints (in
    :attr:`Plant.joint_names` order) in qpos, qvel/qfrc_applied and ctrl; ``site`` is the tool site.
    ``step_mode`` says how the tick makes a tick's first physics step (:func:`step_mode`).
    """
    model_address: int
    data_address: int
    n_substeps: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    qfrc_applied: np.ndarray
    site_xpos: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    warning_numbers: np.ndarray
    q_address: np.ndarray
    dq_address: np.ndarray
    actuator: np.ndarray
    site: int
    max_joint_speed_rad_s: float
    step_mode: int


#: :attr:`PlantView.step_mode`: the first physics step of a tick is ``mj_step`` itself (after an
#: ``mj_kinematics`` for the tick's poses), or ``mj_step``'s own calls made one by one (mj_checkPos,
#: mj_checkVel, mj_forward, mj_checkAcc, then the integrator: mj_Euler, mj_RungeKutta, mj_implicit),
#: the poses read after its mj_forward
STEP_WHOLE, STEP_EULER, STEP_RK4, STEP_IMPLICIT = -1, 0, 1, 2
_STEP_MODES = {mujoco.mjtIntegrator.mjINT_EULER: STEP_EULER, mujoco.mjtIntegrator.mjINT_RK4: STEP_RK4,
               mujoco.mjtIntegrator.mjINT_IMPLICIT: STEP_IMPLICIT,
               mujoco.mjtIntegrator.mjINT_IMPLICITFAST: STEP_IMPLICIT}


def step_mode(model: mujoco.MjModel) -> int:
    """How the compiled tick steps ``model`` (:data:`STEP_WHOLE` ...): in ``mj_step``'s own calls
    where its integrator is one of MuJoCo's four and the forward/inverse comparison is off (then
    ``mj_step`` makes no other call: the same numbers, and the poses of the tick's state come free
    with its ``mj_forward``), else ``mj_step`` whole."""
    if model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_FWDINV:
        return STEP_WHOLE
    return _STEP_MODES.get(mujoco.mjtIntegrator(model.opt.integrator), STEP_WHOLE)


def active_joints(options: PlantOptions) -> tuple[str, ...]:
    """The joints that remain after welding, in the model's order."""
    return tuple(j for j in robot_of(options).joints if j not in options.weld)


class Plant:
    """One MuJoCo arm, stepped one control period at a time.

    Args:
        options: the plant variant.
        control_period_s: how long one torque is held (s); an integer multiple of the timestep.
    """

    @callbacks_off()
    def __init__(self, options: PlantOptions, control_period_s: float):
        self.options = options
        self.robot = robot = robot_of(options)
        spec = build_spec(robot, options)            # bad options are refused here, naming the key
        try:
            self.model = lean(spec.compile())
        except ValueError as exc:                     # MuJoCo's compiler refuses the variant
            raise ConfigError(f"plant: MuJoCo cannot compile model {robot.name} with these options "
                              "(mass_scale, inertia_scale, damping, frictionloss, armature, timestep_s): "
                              f"{exc}") from None
        self.data = mujoco.MjData(self.model)
        self.timestep_s = float(self.model.opt.timestep)
        ratio = control_period_s / self.timestep_s
        if not ratio <= MAX_SUBSTEPS:
            raise ConfigError(f"control_period_s = {control_period_s!r} is {ratio:.3g} physics steps of timestep_s = "
                              f"{self.timestep_s!r}; allowed: at most {MAX_SUBSTEPS} steps per control tick")
        n_sub = int(round(ratio))
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * max(1.0, ratio):
            raise ConfigError(
                f"control_period_s = {control_period_s!r} is not an integer multiple of the physics "
                f"timestep_s = {self.timestep_s!r} (ratio {ratio:.6g})")
        self.n_substeps = n_sub
        self.control_period_s = n_sub * self.timestep_s
        self.joint_names: tuple[str, ...] = active_joints(options)
        self.link_names: tuple[str, ...] = robot.links
        m = self.model
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self._dadr = np.array([m.jnt_dofadr[j] for j in jid])
        aid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, robot.actuators[robot.joints.index(j)])
               for j in self.joint_names]
        if min(jid + aid) < 0:
            raise ConfigError(f"model {robot.name}: a joint or actuator of its Robot record is missing from "
                              f"{robot.mjcf_path}")
        self._aid = np.array(aid)
        #: the tool site's id in the compiled model
        self.site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.site) if robot.site else -1
        self.link_body_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
                                       for n in self.link_names])
        self.n_joints = len(jid)
        #: every body but the world, in MuJoCo order (the bodies whose poses are logged)
        self.body_names: tuple[str, ...] = tuple(
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(1, m.nbody))
        #: actuator torque limits, N m, from the MJCF's ctrlrange (symmetric)
        self.torque_limit_nm = np.abs(m.actuator_ctrlrange[self._aid]).max(axis=1)
        self._contiguous = (np.array_equal(self._qadr, np.arange(self.n_joints))
                            and np.array_equal(self._dadr, np.arange(self.n_joints))
                            and np.array_equal(self._aid, np.arange(self.n_joints)))
        self._mass = np.zeros((m.nv, m.nv))
        # live views of MjData, resolved once (slices where the joints are contiguous)
        d = self.data
        self._warn_numbers = d.warning.number          # live: every warning's count
        self._warn_total = 0
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._qfrc_applied = d.qfrc_applied
        #: where the joints' angles / velocities sit in qpos / qvel (slices where contiguous)
        self.q_index = _as_index(self._qadr)
        self.dq_index = _as_index(self._dadr)
        self._q_view = d.qpos[self.q_index] if isinstance(self.q_index, slice) else None
        self._dq_view = d.qvel[self.dq_index] if isinstance(self.dq_index, slice) else None
        self._max_speed = float(options.max_joint_speed_rad_s)
        self._site_xpos, self._xpos, self._xquat = d.site_xpos, d.xpos, d.xquat
        self.reset()

    @property
    def actuator_ids(self) -> np.ndarray:
        """Each joint's actuator (:attr:`joint_names` order): its index in ``data.ctrl`` (a copy)."""
        return self._aid.copy()

    def kernel_view(self) -> PlantView:
        """The plant's MuJoCo arrays and addresses for compiled code (live: no copies).

        The addresses come from the bindings' ``_address``, the one way MuJoCo's Python package
        gives a struct's pointer to C callers; nothing else of MuJoCo's internals is read.
        """
        d = self.data
        return PlantView(self.model._address, d._address, self.n_substeps, d.qpos, d.qvel, d.ctrl,
                         d.qfrc_applied, d.site_xpos, d.xpos, d.xquat, self._warn_numbers,
                         self._qadr.astype(np.int64), self._dadr.astype(np.int64), self._aid.astype(np.int64),
                         int(self.site_id), float(self.options.max_joint_speed_rad_s), step_mode(self.model))

    @property
    def warning_count(self) -> int:
        """MuJoCo warnings counted so far that :meth:`check` has accepted as harmless (the baseline
        a stepping loop compares ``warning_numbers.sum()`` with)."""
        return self._warn_total

    def invalidate_derived(self) -> None:
        """Tell the plant that something stepped it behind its back (compiled code): derived
        quantities are recomputed by the next accessor."""
        self._fresh = ""

    # -- state -----------------------------------------------------------------------------
    @callbacks_off()
    def reset(self, q_rad: np.ndarray | None = None, dq_rad_s: np.ndarray | None = None) -> None:
        """Back to t = 0 at joint angles ``q_rad`` (rad) and velocities ``dq_rad_s`` (rad/s)."""
        mujoco.mj_resetData(self.model, self.data)
        if q_rad is not None:
            self.data.qpos[self._qadr] = self._vec(q_rad, Q_RAD)
        if dq_rad_s is not None:
            self.data.qvel[self._dadr] = self._vec(dq_rad_s, DQ_RAD_S)
        mujoco.mj_forward(self.model, self.data)
        self._fresh = "forward"
        self._warn_total = int(self._warn_numbers.sum())

    def self_contacts(self, q_rad: np.ndarray, depth_m: float) -> list[tuple[str, str, float]]:
        """The contacts between two of the arm's own bodies (neither the world) deeper than
        ``depth_m`` (m) at joint angles ``q_rad`` (rad): (body, body, depth m), deepest first; the
        plant is left reset at ``q_rad``."""
        self.reset(q_rad)
        m, d = self.model, self.data
        out = []
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if b1 and b2 and -c.dist > depth_m:
                out.append((mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1) or str(b1),
                            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2) or str(b2), float(-c.dist)))
        return sorted(out, key=lambda x: -x[2])

    def _vec(self, x, what: str) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_joints,):
            raise ValueError(f"{what} must have shape ({self.n_joints},), got {x.shape}")
        return x

    @callbacks_off()
    def step(self, tau_nm, external_nm: np.ndarray | None = None) -> None:
        """Hold actuator torques ``tau_nm`` (N m, shape (n_joints,)) for one control period, or, given
        a function ``tau_nm(j)``, apply its torques over each physics step j of the period.

        ``external_nm`` (N m, shape (n_joints,)) is an external joint torque (a disturbance), held
        over the same period; it bypasses the actuators and their limits.
        """
        if callable(tau_nm):
            pass
        elif self._contiguous:
            self._ctrl[: self.n_joints] = tau_nm
        else:
            self._ctrl[self._aid] = tau_nm
        if external_nm is not None:
            self._qfrc_applied[self._dadr] = external_nm
        if callable(tau_nm):
            for j in range(self.n_substeps):      # a torque per physics step (afismc.sim.realism)
                self._ctrl[self._aid] = tau_nm(j)
                mujoco.mj_step(self.model, self.data)
        else:
            mujoco.mj_step(self.model, self.data, self.n_substeps)
        self._fresh = ""
        # the cheap test every step (NaN fails the comparison); the diagnosis only on a failure
        dq = self._dq_view if self._dq_view is not None else self._qvel[self._dadr]
        if self._warn_numbers.sum() != self._warn_total or not np.abs(dq).max() <= self._max_speed:
            self.check()

    def check(self) -> None:
        """Diagnose the current state: raise :class:`DivergenceError` (time, joint, reason) if it
        diverged; otherwise accept the warnings counted so far as harmless and return."""
        d = self.data
        qv = d.qvel[self._dadr]
        qp = d.qpos[self._qadr]
        problem = None
        joint = None
        for w in _BAD_WARNINGS:
            if d.warning[w].number > 0:
                problem = f"MuJoCo warning {mujoco.mjtWarning(w).name}"
                info = d.warning[w].lastinfo
                joint = self.joint_names[info] if 0 <= info < self.n_joints else None
                break
        if problem is None:
            bad = ~(np.isfinite(qv) & np.isfinite(qp))
            fast = np.abs(qv) > self.options.max_joint_speed_rad_s
            if bad.any():
                joint = self.joint_names[int(np.argmax(bad))]
                problem = "non-finite joint state"
            elif fast.any():
                i = int(np.argmax(fast))
                joint = self.joint_names[i]
                problem = (f"joint speed {qv[i]:.4g} rad/s beyond the bound "
                           f"max_joint_speed_rad_s = {self.options.max_joint_speed_rad_s}")
        if problem is None:       # a harmless warning (none of the bad ones): carry on
            self._warn_total = int(self._warn_numbers.sum())
            return
        t = float(d.time)
        raise DivergenceError(f"simulation diverged at t = {t:.6f} s, joint {joint}: {problem}",
                              t, joint)

    # -- named accessors -------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return float(self.data.time)

    def joint_angles(self) -> np.ndarray:
        """Joint angles, rad, shape (n_joints,) (a copy)."""
        return self._qpos[self._qadr]

    def joint_velocities(self) -> np.ndarray:
        """Joint velocities, rad/s, shape (n_joints,) (a copy)."""
        return self._qvel[self._dadr]

    def joint_state_into(self, q_rad: np.ndarray, dq_rad_s: np.ndarray) -> None:
        """Write joint angles (rad) and velocities (rad/s) into two (n_joints,) arrays."""
        if self._q_view is not None:
            q_rad[:] = self._q_view
            dq_rad_s[:] = self._dq_view
        else:
            q_rad[:] = self._qpos[self._qadr]
            dq_rad_s[:] = self._qvel[self._dadr]

    @callbacks_off()
    def _ensure(self, level: str) -> None:
        if level == "kinematics" and self._fresh in ("kinematics", "forward"):
            return
        if level == "forward" and self._fresh == "forward":
            return
        if level == "kinematics":
            mujoco.mj_kinematics(self.model, self.data)
            self._fresh = "kinematics"
        else:
            mujoco.mj_forward(self.model, self.data)
            self._fresh = "forward"

    def tip_position(self) -> np.ndarray:
        """World position of the tool site, m, shape (3,)."""
        if self._fresh == "":
            mujoco.mj_kinematics(self.model, self.data)
            self._fresh = "kinematics"
        if self.site_id < 0:
            return np.full(3, np.nan)            # an arm without a tool site has no tool point
        return self._site_xpos[self.site_id]

    def body_poses_into(self, pos_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Write the world poses of :attr:`body_names` into ``pos_m`` (nb, 3) and ``quat_wxyz`` (nb, 4)."""
        self._ensure("kinematics")
        pos_m[:] = self._xpos[1:]
        quat_wxyz[:] = self._xquat[1:]

    def mass_matrix(self) -> np.ndarray:
        """Joint-space mass matrix M(q), kg m^2, shape (n_joints, n_joints)."""
        self._ensure("forward")
        mujoco.mj_fullM(self.model, self.data, self._mass)
        return self._mass[np.ix_(self._dadr, self._dadr)].copy()

    def bias_forces(self) -> np.ndarray:
        """C(q, dq) dq + g(q), N m, shape (n_joints,)."""
        self._ensure("forward")
        return self.data.qfrc_bias[self._dadr].copy()

    def energy_j(self) -> float:
        """Total mechanical energy (potential + kinetic), J (computed on demand: see :func:`lean`)."""
        self._ensure("forward")
        mujoco.mj_energyPos(self.model, self.data)
        mujoco.mj_energyVel(self.model, self.data)
        return float(self.data.energy.sum())

    def mjcf(self) -> str:
        """The model as MJCF text, exactly as it runs (variants applied; rebuilt from the options,
        so a plant keeps no spec in memory)."""
        return build_spec(self.robot, self.options).to_xml()

    def describe(self) -> dict:
        """Derived facts about this plant, for logs and summaries."""
        return {
            "model": self.robot.name,
            "timestep_s": self.timestep_s,
            "n_substeps": self.n_substeps,
            "control_period_s": self.control_period_s,
            "integrator": mujoco.mjtIntegrator(self.model.opt.integrator).name,
            "torque_limit_nm": self.torque_limit_nm.tolist(),
            "link_mass_kg": self.model.body_mass[self.link_body_ids].tolist(),
        }

