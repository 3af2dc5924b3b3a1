"""Kinematics of the planar 3-link arm (thesis §3.1.1), vectorised over leading axes.

Thesis coordinates (X, Y) are the arm's plane; in the MuJoCo world they are (x, z) (see
``models/planar3.xml``).  A pose is (x_m, y_m, phi_rad), phi = q1 + q2 + q3 the tool orientation.
"""

from __future__ import annotations

import numpy as np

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
