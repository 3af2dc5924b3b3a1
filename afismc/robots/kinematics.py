"""Any arm's tool-site kinematics from its own MuJoCo model: forward, Jacobian, inverse.

:class:`SiteKinematics` compiles the robot's MJCF welded like the plant and reads the tool site
with MuJoCo's ``mj_kinematics`` and ``mj_jacSite``.  The inverse kinematics of a path is damped
least squares on the site's position Jacobian (Nakamura and Hanafusa 1986; Wampler 1986),
warm-started from the previous point, and checked: a point the arm cannot reach within
``tolerance_m`` is refused naming the arm, the time and the distance left.  The planar arm's
closed form (:func:`afismc.robots.planar3.forward`) is the oracle the tests hold it to.

Written here because neither MuJoCo nor Pinocchio (``pin``, a test dependency only) ships an
inverse kinematics of a path; the iteration is twelve lines.
"""

from __future__ import annotations

import logging
import time

import mujoco
import numpy as np

from afismc import interrupts
from afismc.errors import ConfigError
from afismc.robots.mjc import callbacks_off
from afismc.robots.robot import Robot, build_spec

#: a long path's inverse kinematics reports how far it got this often, s (to the ``afismc`` logger,
#: which the command line prints on stderr: a 600 s path is minutes of silence otherwise)
IK_PROGRESS_EVERY_S = 5.0

log = logging.getLogger("afismc")


class _Weld:
    """The plant-option fields :func:`build_spec` reads, for a model of the kinematics only."""

    def __init__(self, weld, weld_rad):
        self.weld, self.weld_rad = tuple(weld), tuple(weld_rad)
        self.mass_scale = self.inertia_scale = (1.0,)
        self.damping_nm_s_per_rad = self.frictionloss_nm = self.armature_kg_m2 = None
        self.timestep_s, self.integrator = None, "file"


class SiteKinematics:
    """The tool site of ``robot`` welded at ``weld``/``weld_rad``: q (rad, n active joints) -> m."""

    @callbacks_off()
    def __init__(self, robot: Robot, weld=(), weld_rad=()):
        if robot.site is None:
            raise ConfigError(f"arm {robot.name} has no tool site (plant.tool_site): it has no tool point to follow a "
                              "Cartesian path with")
        self.robot = robot
        self.model = build_spec(robot, _Weld(weld, weld_rad)).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        active = [j for j in robot.joints if j not in weld]
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in active]
        self.q_address = np.array([m.jnt_qposadr[j] for j in jid])
        self.dq_address = np.array([m.jnt_dofadr[j] for j in jid])
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.site)
        self.n_joints = len(active)
        lo_hi = np.array([m.jnt_range[j] for j in jid], dtype=float)
        limited = np.array([bool(m.jnt_limited[j]) for j in jid])
        self.lower_rad = np.where(limited, lo_hi[:, 0], -np.inf)
        self.upper_rad = np.where(limited, lo_hi[:, 1], np.inf)
        self._jac = np.zeros((3, m.nv))

    @callbacks_off()
    def _at(self, q: np.ndarray) -> None:
        self.data.qpos[self.q_address] = q
        mujoco.mj_kinematics(self.model, self.data)

    def forward(self, q: np.ndarray) -> np.ndarray:
        """Tool point, world m, (..., 3) for joint angles (..., n) rad."""
        q = np.asarray(q, dtype=float)
        rows = q.reshape(-1, self.n_joints)
        out = np.empty((len(rows), 3))
        for i, row in enumerate(rows):
            self._at(row)
            out[i] = self.data.site_xpos[self.site]
        return out.reshape(q.shape[:-1] + (3,))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d(tool point)/dq, m/rad, (3, n) at one configuration."""
        self._at(np.asarray(q, dtype=float))
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_jacSite(self.model, self.data, self._jac, None, self.site)
        return self._jac[:, self.dq_address].copy()

    @property
    def rank(self) -> int:
        """The position Jacobian's rank away from singularities (at most 3; 2 for an arm moving in a
        plane): the largest numerical rank at 16 seeded random configurations within the limits."""
        if not hasattr(self, "_rank"):
            rng = np.random.default_rng(0)
            lo, hi = np.maximum(self.lower_rad, -np.pi), np.minimum(self.upper_rad, np.pi)
            self._rank = max(int(np.linalg.matrix_rank(self.jacobian(rng.uniform(lo, hi)), tol=1e-9))
                             for _ in range(16))
        return self._rank

    def manipulability(self, q: np.ndarray) -> np.ndarray:
        """Along joint angles (N, n) rad: the product of the position Jacobian's :attr:`rank`
        largest singular values (Yoshikawa's measure sqrt(det(J J^T)) when that rank is 3), m^rank;
        0 at a singularity."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        r = self.rank
        return np.array([float(np.prod(np.linalg.svd(self.jacobian(row), compute_uv=False)[:r])) for row in q])

    def inverse(self, path_m: np.ndarray, q_start: np.ndarray, t_s: np.ndarray, *, damping: float = 1e-3,
                tolerance_m: float = 1e-9, max_iterations: int = 200, reach_m: float = 1e-6) -> np.ndarray:
        """Joint angles (N, n) rad whose tool point follows ``path_m`` (N, 3), point after point,
        each solved by damped least squares from the previous (the first from ``q_start``).

        Raises ConfigError naming the arm and the time when a point stays farther than
        ``reach_m`` from the path (out of reach, or beyond a joint limit)."""
        q = np.asarray(q_start, dtype=float).copy()
        out = np.empty((len(path_m), self.n_joints))
        lam2 = damping ** 2
        last = time.monotonic()
        for k, target in enumerate(path_m):
            if k % 256 == 0:
                interrupts.check()                  # Ctrl-C lands within a few ms of a long path's load
                if time.monotonic() - last >= IK_PROGRESS_EVERY_S:
                    last = time.monotonic()
                    log.info("reference: inverse kinematics of arm %s: %d of %d path points (%.0f %%)",
                             self.robot.name, k, len(path_m), 100.0 * k / len(path_m))
            for _ in range(max_iterations if k == 0 else max_iterations // 4):
                self._at(q)
                err = target - self.data.site_xpos[self.site]
                if float(err @ err) <= tolerance_m ** 2:
                    break
                J = self.jacobian(q)
                q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), err), self.lower_rad, self.upper_rad)
            self._at(q)
            miss = float(np.linalg.norm(target - self.data.site_xpos[self.site]))
            if not miss <= reach_m:
                miss = self._closest(q, target, max_iterations)
                raise ConfigError(f"reference: arm {self.robot.name} cannot reach the path at t = {t_s[k]:.4g} s: its "
                                  f"tool site {self.robot.site!r} comes no closer than {miss * 1000:.4g} mm to "
                                  f"{np.array2string(target, precision=4)} m (out of reach or beyond a joint limit)")
            out[k] = q
        return out

    def _closest(self, q: np.ndarray, target: np.ndarray, iterations: int) -> float:
        """How close the tool site comes to an unreachable ``target`` (m): damped least squares from
        ``q`` with a damping that grows where a step does not help (the warm start's few iterations
        stop short of the closest point), the best distance seen."""
        q, best, lam = q.copy(), np.inf, 1e-2
        for _ in range(4 * iterations):
            self._at(q)
            err = target - self.data.site_xpos[self.site]
            d = float(np.linalg.norm(err))
            if d < best * (1 - 1e-12):
                best = d
            else:
                lam = min(2.0 * lam, 1e3)
            J = self.jacobian(q)
            q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(3), err), self.lower_rad, self.upper_rad)
        return best
