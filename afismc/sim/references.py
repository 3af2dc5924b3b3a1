"""Reference trajectories q_d(t), dq_d(t), ddq_d(t) in closed form, vectorised over time.

Joint-space kinds (``ramp``, ``sine``, ``chirp``, ``step``, ``quintic``) act on the joints listed
in ``joints`` (1-based; default all); the other joints hold ``q0_rad``.  Cartesian kinds
(``line``, ``circle``, ``lemniscate``) move an arm's tool point:

* given in two coordinates, (X, Y) in the planar arm's plane, at a constant orientation
  ``phi_rad``, through the planar arm's closed-form inverse kinematics (eqs. 3.17-3.22):
  dq_d = J^-1 dp, ddq_d = J^-1 (ddp - dJ dq_d); for the unwelded planar arm only;
* given in three (world x, y, z, m; a circle's plane by its ``normal``), on any arm with a tool
  site, through the arm's own MuJoCo kinematics (:class:`afismc.robots.kinematics.SiteKinematics`,
  damped least squares point after point, warm-started from ``q0_rad``), with dq_d and ddq_d the
  second-order differences of q_d on the tick grid.

A path the arm cannot follow (out of its workspace or reach, near a singularity of the planar
arm, two coordinates for another arm) is refused naming the arm, before any simulation starts.

Per-joint tuples take one value (for all joints) or one per joint.  Units: rad, rad/s, rad/s^2,
m, s, Hz.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Union

import numpy as np

from afismc.config import param, per_joint
from afismc.errors import ConfigError
from afismc.robots import ROBOTS, robot_of
from afismc.robots import planar3 as kin
from afismc.robots.kinematics import SiteKinematics


@dataclass(frozen=True)
class RampRef:
    """q_d = q0 + rate t."""
    kind: Literal["ramp"] = "ramp"
    joints: tuple[int, ...] = param((0,), ge=0, doc="1-based joints that move; 0 = all")
    q0_rad: tuple[float, ...] = param((0.0,), doc="q_d(0) per joint, rad")
    rate_rad_s: tuple[float, ...] = param((0.1,), doc="slope of each moving joint, rad/s")


@dataclass(frozen=True)
class SineRef:
    """q_d = q0 + A sin(2 pi f t + phase)."""
    kind: Literal["sine"] = "sine"
    joints: tuple[int, ...] = param((0,), ge=0, doc="1-based joints that move; 0 = all")
    q0_rad: tuple[float, ...] = param((0.0,), doc="centre of the sine per joint, rad")
    amplitude_rad: tuple[float, ...] = param((0.5,), doc="amplitude A of each moving joint, rad")
    frequency_hz: tuple[float, ...] = param((0.25,), ge=0.0, doc="frequency f, Hz")
    phase_rad: tuple[float, ...] = param((0.0,), doc="phase at t = 0, rad")


@dataclass(frozen=True)
class ChirpRef:
    """q_d = q0 + A sin(theta(t)), a linear frequency sweep from f0 to f1 over ``sweep_time_s``,
    then at f1: theta = 2 pi (f0 t + (f1 - f0) t^2 / (2 T)) for t <= T, continued at f1 after."""
    kind: Literal["chirp"] = "chirp"
    joints: tuple[int, ...] = param((0,), ge=0, doc="1-based joints that move; 0 = all")
    q0_rad: tuple[float, ...] = param((0.0,), doc="centre per joint, rad")
    amplitude_rad: tuple[float, ...] = param((0.2,), doc="amplitude A of each moving joint, rad")
    f0_hz: tuple[float, ...] = param((0.1,), ge=0.0, doc="frequency at t = 0, Hz")
    f1_hz: tuple[float, ...] = param((1.0,), ge=0.0, doc="frequency at the end of the sweep, Hz")
    sweep_time_s: float = param(4.0, gt=0.0, doc="duration T of the sweep, s")


@dataclass(frozen=True)
class StepRef:
    """q_d = q0 + height * H(t - step_time_s) (dq_d = ddq_d = 0)."""
    kind: Literal["step"] = "step"
    joints: tuple[int, ...] = param((0,), ge=0, doc="1-based joints that move; 0 = all")
    q0_rad: tuple[float, ...] = param((0.0,), doc="value before the step per joint, rad")
    height_rad: tuple[float, ...] = param((0.5,), doc="step height of each moving joint, rad")
    step_time_s: float = param(0.0, ge=0.0, doc="time of the step, s")


@dataclass(frozen=True)
class QuinticRef:
    """Rest-to-rest quintic from q0 to q1 over [start_time_s, start_time_s + move_time_s]."""
    kind: Literal["quintic"] = "quintic"
    joints: tuple[int, ...] = param((0,), ge=0, doc="1-based joints that move; 0 = all")
    q0_rad: tuple[float, ...] = param((0.0,), doc="start angle per joint, rad")
    q1_rad: tuple[float, ...] = param((0.5,), doc="end angle of each moving joint, rad")
    move_time_s: float = param(2.0, gt=0.0, doc="duration of the move, s")
    start_time_s: float = param(0.0, ge=0.0, doc="time the move starts, s")


@dataclass(frozen=True)
class LineRef:
    """Tool point on a straight line, rest-to-rest with a quintic time law."""
    kind: Literal["line"] = "line"
    start_m: tuple[float, ...] = param((0.35, 0.1), doc="start of the tool point, m: (X, Y) in the planar arm's "
                                                        "plane, or world (x, y, z) for any arm with a tool site")
    end_m: tuple[float, ...] = param((0.2, 0.3), doc="end, m, as many coordinates as start_m")
    phi_rad: float = param(0.0, doc="tool orientation q1 + q2 + q3 along a planar path, rad")
    move_time_s: float = param(3.0, gt=0.0, doc="duration of the move (quintic time law), s")
    elbow: Literal["up", "down"] = param("up", doc="inverse-kinematics branch of a planar path")
    min_abs_det: float = param(1e-3, gt=0.0, doc="smallest |det J| allowed along a planar path, m^2 (J in m/rad); "
                               "along a 3D path, the product of the tool site's position Jacobian's r largest "
                               "singular values (r its rank, at most 3), m^r")
    q0_rad: tuple[float, ...] = param((0.0,), doc="where a 3D path's inverse kinematics starts, rad per joint")


@dataclass(frozen=True)
class CircleRef:
    """Tool point on a circle at constant angular speed."""
    kind: Literal["circle"] = "circle"
    center_m: tuple[float, ...] = param((0.3, 0.1), doc="centre, m: (X, Y) in the planar arm's plane, or world "
                                                        "(x, y, z) for any arm with a tool site")
    normal: tuple[float, float, float] = param((0.0, 0.0, 1.0), doc="normal of a 3D circle's plane (world, any "
                                               "length, 1); angle 0 is world x projected on the plane (or y)")
    radius_m: float = param(0.08, gt=0.0, doc="radius, m")
    period_s: float = param(4.0, gt=0.0, doc="time of one revolution, s")
    start_angle_rad: float = param(0.0, doc="angle of the tool point on the circle at t = 0, rad")
    phi_rad: float = param(0.0, doc="tool orientation q1 + q2 + q3 along a planar path, rad")
    elbow: Literal["up", "down"] = param("up", doc="inverse-kinematics branch of a planar path")
    min_abs_det: float = param(1e-3, gt=0.0, doc="smallest |det J| allowed along a planar path, m^2 (J in m/rad); "
                               "along a 3D path, the product of the tool site's position Jacobian's r largest "
                               "singular values (r its rank, at most 3), m^r")
    q0_rad: tuple[float, ...] = param((0.0,), doc="where a 3D path's inverse kinematics starts, rad per joint")


@dataclass(frozen=True)
class LemniscateRef:
    """Tool point on a figure eight (Gerono's lemniscate) at constant parameter speed:
    p = c + a sin(theta) u + (a / 2) sin(2 theta) v, theta = start + 2 pi t / period; (u, v) the
    plane's axes (the planar arm's X and Y; for a 3D path, as a circle's)."""
    kind: Literal["lemniscate"] = "lemniscate"
    center_m: tuple[float, ...] = param((0.3, 0.1), doc="centre (the crossing), m: (X, Y) in the planar arm's "
                                                        "plane, or world (x, y, z) for any arm with a tool site")
    normal: tuple[float, float, float] = param((0.0, 0.0, 1.0), doc="normal of a 3D path's plane (world, any "
                                               "length, 1)")
    half_width_m: float = param(0.08, gt=0.0, doc="a: half the figure's width along u, m (its height is a)")
    period_s: float = param(4.0, gt=0.0, doc="time of one figure eight, s")
    start_angle_rad: float = param(0.0, doc="theta at t = 0, rad")
    phi_rad: float = param(0.0, doc="tool orientation q1 + q2 + q3 along a planar path, rad")
    elbow: Literal["up", "down"] = param("up", doc="inverse-kinematics branch of a planar path")
    min_abs_det: float = param(1e-3, gt=0.0, doc="smallest |det J| allowed along a planar path, m^2 (J in m/rad); "
                               "along a 3D path, the product of the tool site's position Jacobian's r largest "
                               "singular values (r its rank, at most 3), m^r")
    q0_rad: tuple[float, ...] = param((0.0,), doc="where a 3D path's inverse kinematics starts, rad per joint")


ReferenceConfig = Union[RampRef, SineRef, ChirpRef, StepRef, QuinticRef, LineRef, CircleRef, LemniscateRef]
REFERENCE_KINDS: dict[str, type] = {str(c.__dataclass_fields__["kind"].default): c
                                    for c in (RampRef, SineRef, ChirpRef, StepRef, QuinticRef, LineRef, CircleRef,
                                              LemniscateRef)}


def _lemniscate(cfg: "LemniscateRef", t: np.ndarray):
    """(a sin th, (a/2) sin 2th) and its first two time derivatives, each (N, 2), m, m/s, m/s^2."""
    w = 2 * np.pi / cfg.period_s
    th = cfg.start_angle_rad + w * t
    a = cfg.half_width_m
    pos = np.stack([a * np.sin(th), 0.5 * a * np.sin(2 * th)], axis=-1)
    vel = np.stack([a * w * np.cos(th), a * w * np.cos(2 * th)], axis=-1)
    acc = np.stack([-a * w**2 * np.sin(th), -2 * a * w**2 * np.sin(2 * th)], axis=-1)
    return pos, vel, acc


def _moving(cfg, n: int) -> np.ndarray:
    joints = cfg.joints
    if joints == (0,):
        return np.ones(n, dtype=bool)
    mask = np.zeros(n, dtype=bool)
    for j in joints:
        if not 1 <= j <= n:
            raise ConfigError(f"reference.joints: joint {j} does not exist; allowed: 1..{n} or 0 (all)")
        mask[j - 1] = True
    return mask


def _quintic(s: np.ndarray):
    """Normalised rest-to-rest profile on s in [0, 1]: value, d/ds, d2/ds2."""
    s = np.clip(s, 0.0, 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5,
            30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3)


def sample(cfg: ReferenceConfig, t_s: np.ndarray, n_joints: int, plant=None):
    """(q_d rad, dq_d rad/s, ddq_d rad/s^2), each of shape (len(t_s), n_joints).  A Cartesian
    kind needs ``plant`` (the plant's options: whose kinematics, welded how)."""
    t = np.asarray(t_s, dtype=float)[:, None]
    if isinstance(cfg, (LineRef, CircleRef, LemniscateRef)):
        return _cartesian(cfg, t[:, 0], n_joints, plant)
    n = n_joints
    q0 = per_joint(cfg.q0_rad, n, "reference.q0_rad")
    move = _moving(cfg, n)
    zeros = np.zeros((t.shape[0], n))
    if isinstance(cfg, RampRef):
        rate = per_joint(cfg.rate_rad_s, n, "reference.rate_rad_s") * move
        return q0 + rate * t, zeros + rate, zeros.copy()
    if isinstance(cfg, SineRef):
        A = per_joint(cfg.amplitude_rad, n, "reference.amplitude_rad") * move
        w = 2 * np.pi * per_joint(cfg.frequency_hz, n, "reference.frequency_hz")
        ph = per_joint(cfg.phase_rad, n, "reference.phase_rad")
        arg = w * t + ph
        return q0 + A * np.sin(arg), A * w * np.cos(arg), -A * w**2 * np.sin(arg)
    if isinstance(cfg, ChirpRef):
        A = per_joint(cfg.amplitude_rad, n, "reference.amplitude_rad") * move
        f0 = per_joint(cfg.f0_hz, n, "reference.f0_hz")
        f1 = per_joint(cfg.f1_hz, n, "reference.f1_hz")
        T = cfg.sweep_time_s
        k = (f1 - f0) / T                                   # Hz/s
        tc = np.minimum(t, T)
        arg = 2 * np.pi * (f0 * tc + 0.5 * k * tc**2 + f1 * (t - tc))
        w = 2 * np.pi * np.where(t <= T, f0 + k * t, f1)    # d(arg)/dt, rad/s
        dw = 2 * np.pi * np.where(t <= T, k, 0.0)           # rad/s^2
        return (q0 + A * np.sin(arg), A * w * np.cos(arg),
                -A * w**2 * np.sin(arg) + A * dw * np.cos(arg))
    if isinstance(cfg, StepRef):
        h = per_joint(cfg.height_rad, n, "reference.height_rad") * move
        on = (t >= cfg.step_time_s).astype(float)
        return q0 + h * on, zeros.copy(), zeros.copy()
    if isinstance(cfg, QuinticRef):
        q1 = np.where(move, per_joint(cfg.q1_rad, n, "reference.q1_rad"), q0)
        T = cfg.move_time_s
        p, dp, ddp = _quintic((t - cfg.start_time_s) / T)
        dq = q1 - q0
        return q0 + dq * p, dq * dp / T, dq * ddp / T**2
    raise TypeError(f"unknown reference config {cfg!r}")


def _cartesian(cfg, t: np.ndarray, n_joints: int, plant):
    robot = robot_of(plant if plant is not None else "planar3")
    point = cfg.start_m if isinstance(cfg, LineRef) else cfg.center_m
    key = "start_m" if isinstance(cfg, LineRef) else "center_m"
    if isinstance(cfg, LineRef) and len(cfg.end_m) != len(cfg.start_m):
        raise ConfigError(f"reference ({cfg.kind}): end_m has {len(cfg.end_m)} coordinates, start_m "
                          f"{len(cfg.start_m)}; allowed: both (X, Y) or both (x, y, z)")
    if len(point) == 3:
        return _site_path(cfg, t, n_joints, plant, robot)
    if len(point) != 2:
        raise ConfigError(f"reference ({cfg.kind}): {key} has {len(point)} coordinates; allowed: 2 (the planar arm's "
                          "X, Y) or 3 (world x, y, z, m)")
    welded = plant is not None and bool(plant.weld)
    if robot is not ROBOTS["planar3"] or welded:
        raise ConfigError(f"reference ({cfg.kind}): {key} = {list(point)} is a point in the planar 3-link arm's "
                          f"plane, but the arm is {robot.name}" + (" with welded joints" if welded else "")
                          + f"; give it world (x, y, z) in m ({key} = [x, y, z]), followed through {robot.name}'s "
                            "own kinematics")
    if cfg.q0_rad != (0.0,):
        raise ConfigError(f"reference ({cfg.kind}): q0_rad starts a 3D path's inverse kinematics; a planar path "
                          "(two coordinates) has its closed form (elbow) instead")
    if getattr(cfg, "normal", (0.0, 0.0, 1.0)) != (0.0, 0.0, 1.0):
        raise ConfigError(f"reference ({cfg.kind}): normal = {list(cfg.normal)} tilts a 3D path's plane; a planar "
                          f"path ({key} with two coordinates) lies in the arm's plane; allowed: {key} = [x, y, z] "
                          "with a normal, or no normal")
    if isinstance(cfg, LineRef):
        a, b = np.asarray(cfg.start_m), np.asarray(cfg.end_m)
        p, dp, ddp = _quintic(t / cfg.move_time_s)
        T = cfg.move_time_s
        pos = a + (b - a) * p[:, None]
        vel = (b - a) * (dp / T)[:, None]
        acc = (b - a) * (ddp / T**2)[:, None]
    elif isinstance(cfg, LemniscateRef):
        pos, vel, acc = _lemniscate(cfg, t)
        pos = pos + np.asarray(cfg.center_m)
    else:
        w = 2 * np.pi / cfg.period_s
        ang = cfg.start_angle_rad + w * t
        r = cfg.radius_m
        c = np.asarray(cfg.center_m)
        pos = c + r * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        vel = r * w * np.stack([-np.sin(ang), np.cos(ang)], axis=-1)
        acc = -r * w**2 * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    zero = np.zeros((t.shape[0], 1))
    pose = np.concatenate([pos, zero + cfg.phi_rad], axis=-1)
    dpose = np.concatenate([vel, zero], axis=-1)
    ddpose = np.concatenate([acc, zero], axis=-1)
    try:
        q = kin.inverse(pose, elbow=cfg.elbow)
    except kin.UnreachableError as exc:
        raise ConfigError(f"reference ({cfg.kind}) leaves the workspace: {exc}") from None
    J = kin.jacobian(q)
    det = np.abs(np.linalg.det(J))
    if det.min() < cfg.min_abs_det:
        i = int(np.argmin(det))
        raise ConfigError(f"reference ({cfg.kind}) passes near a singularity at t = {t[i]:.4g} s "
                          f"(|det J| = {det[i]:.3g} < min_abs_det = {cfg.min_abs_det})")
    q = np.unwrap(q, axis=0)
    dq = np.linalg.solve(J, dpose[..., None])[..., 0]
    Jd = kin.jacobian_dot(q, dq)
    ddq = np.linalg.solve(J, (ddpose - np.einsum("tij,tj->ti", Jd, dq))[..., None])[..., 0]
    return q, dq, ddq


def _path_points(cfg, t: np.ndarray) -> np.ndarray:
    """The 3D path's points (N, 3), world m."""
    if isinstance(cfg, LineRef):
        a, b = np.asarray(cfg.start_m, dtype=float), np.asarray(cfg.end_m, dtype=float)
        return a + (b - a) * _quintic(t / cfg.move_time_s)[0][:, None]
    nrm = np.asarray(cfg.normal, dtype=float)
    if not np.linalg.norm(nrm) > 0:
        raise ConfigError(f"reference ({cfg.kind}): normal = {list(cfg.normal)} has no direction; allowed: a non-zero "
                          "vector")
    nrm = nrm / np.linalg.norm(nrm)
    axis = np.eye(3)[0] if abs(nrm[0]) < 0.9 else np.eye(3)[1]
    u = axis - (axis @ nrm) * nrm
    u = u / np.linalg.norm(u)
    v = np.cross(nrm, u)
    if isinstance(cfg, LemniscateRef):
        pos = _lemniscate(cfg, t)[0]
        return np.asarray(cfg.center_m, dtype=float) + pos[:, :1] * u + pos[:, 1:] * v
    ang = cfg.start_angle_rad + 2 * np.pi / cfg.period_s * t
    return np.asarray(cfg.center_m, dtype=float) + cfg.radius_m * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)


def _site_path(cfg, t: np.ndarray, n_joints: int, plant, robot):
    """A 3D path through the arm's own kinematics: q_d by inverse kinematics at every tick,
    dq_d and ddq_d its second-order differences (np.gradient) on the tick grid."""
    if cfg.phi_rad != 0.0 or cfg.elbow != "up":
        raise ConfigError(f"reference ({cfg.kind}): phi_rad and elbow are for a planar path (two coordinates); a 3D "
                          "path sets the tool point only")
    weld, weld_rad = (plant.weld, plant.weld_rad) if plant is not None else ((), ())
    kin3 = SiteKinematics(robot, weld, weld_rad)
    q0 = per_joint(cfg.q0_rad, n_joints, "reference.q0_rad")
    q = kin3.inverse(_path_points(cfg, t), q0, t)
    w = kin3.manipulability(q)
    if w.min() < cfg.min_abs_det:
        i = int(np.argmin(w))
        r = kin3.rank
        raise ConfigError(f"reference ({cfg.kind}) passes near a singularity of {robot.name} at t = {t[i]:.4g} s "
                          f"(the tool site's Jacobian: product of its {r} singular values {w[i]:.3g} m^{r} < "
                          f"min_abs_det = {cfg.min_abs_det})")
    if len(t) < 3:
        return q, np.zeros_like(q), np.zeros_like(q)
    dt = float(t[1] - t[0])
    dq = np.gradient(q, dt, axis=0, edge_order=2)
    return q, dq, np.gradient(dq, dt, axis=0, edge_order=2)


def reference_from_dict(raw: dict, where: str, prefix: str = "reference.") -> ReferenceConfig:
    """A reference table (its ``kind``, default ramp, and that kind's keys) as its frozen config;
    the one parser of a reference (a case's, a tuning's)."""
    from afismc.config import build

    kind = raw.get("kind", "ramp")
    if not isinstance(kind, str) or kind not in REFERENCE_KINDS:
        raise ConfigError(f"{where}: key '{prefix}kind' = {kind!r} is not allowed; allowed: "
                          + ", ".join(repr(k) for k in REFERENCE_KINDS))
    return build(REFERENCE_KINDS[kind], raw, where=where, prefix=prefix)
