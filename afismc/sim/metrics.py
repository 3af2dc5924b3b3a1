"""Tracking metrics (thesis Chapter 4 and the usual ones): from a run's arrays, or online.

Errors are e = q - q_d in rad, sampled at the control ticks t_k = k dt; integrals are sums
times dt (rectangle rule, the same rule the controllers integrate with).  A recorded run's
metrics come from its arrays (:func:`tracking_metrics`, :func:`cartesian_metrics`,
:func:`step_metrics`); a run that keeps no trajectory (a study) accumulates the same metrics tick
by tick (:func:`accumulate`, :func:`finish_sums`), tested against the array definitions.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

#: keys of :func:`tracking_metrics`, with units
TRACKING = {
    "rms_rad": "RMS of e over time and joints, rad",
    "max_abs_error_rad": "max |e|, rad",
    "iae_rad_s": "int |e| dt, summed over joints, rad s",
    "ise_rad2_s": "int e^2 dt, summed over joints, rad^2 s",
    "itae_rad_s2": "int t |e| dt (eq. 4.2), summed over joints, rad s^2",
    "control_energy_nm2_s": "int tau^2 dt, summed over joints, N^2 m^2 s",
    "chattering_nm_per_s": "total variation of tau per second, summed over joints, N m / s",
    "saturation_fraction": "fraction of (tick, joint) samples at the torque limit",
    "rms_per_joint_rad": "RMS of e per joint, rad",
    "max_abs_error_per_joint_rad": "max |e| per joint, rad",
    "itae_per_joint_rad_s2": "eq. 4.2 per joint, rad s^2",
}
STEP = {
    "rise_time_s": "10-90 % rise time per moving joint, s (None: never reached 90 %)",
    "settling_time_s": "time after which |q - q_final| stays within 2 % of the step, s",
    "overshoot_pct": "peak beyond the target, % of the step",
    "undershoot_pct": "initial excursion opposite to the step, % of the step",
}
CARTESIAN = {
    "eq41_as_printed_mean_m": "eq. 4.1 as printed, sqrt(dx^2 + dy^2 + dz^2) / 3, averaged over time, m",
    "cartesian_rms_m": "sqrt(mean over time of (dx^2 + dy^2 + dz^2) / 3), m",
}
ALL_METRICS = {**TRACKING, **STEP, **CARTESIAN}


def tracking_metrics(t_s, e_rad, tau_nm, dt_s, torque_limit_nm) -> dict:
    t = np.asarray(t_s)
    e = np.asarray(e_rad)
    tau = np.asarray(tau_nm)
    duration = max(len(t) * dt_s, dt_s)
    abs_e = np.abs(e)
    at_limit = np.abs(tau) >= np.asarray(torque_limit_nm) * (1 - 1e-12)
    tv = np.abs(np.diff(tau, axis=0)).sum(axis=0) if len(tau) > 1 else np.zeros(tau.shape[1])
    itae_j = (t[:, None] * abs_e).sum(axis=0) * dt_s
    return {
        "rms_rad": float(np.sqrt(np.mean(e**2))),
        "max_abs_error_rad": float(abs_e.max()),
        "iae_rad_s": float(abs_e.sum() * dt_s),
        "ise_rad2_s": float((e**2).sum() * dt_s),
        "itae_rad_s2": float(itae_j.sum()),
        "control_energy_nm2_s": float((tau**2).sum() * dt_s),
        "chattering_nm_per_s": float(tv.sum() / duration),
        "saturation_fraction": float(at_limit.mean()),
        "rms_per_joint_rad": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "max_abs_error_per_joint_rad": abs_e.max(axis=0).tolist(),
        "itae_per_joint_rad_s2": itae_j.tolist(),
    }


def step_metrics(t_s, q_rad, q_initial_rad, q_final_rad, step_time_s: float) -> dict:
    """Step-response figures per joint that moves (|q_final - q_initial| > 0); others None."""
    t = np.asarray(t_s)
    q = np.asarray(q_rad)
    q0 = np.asarray(q_initial_rad)
    q1 = np.asarray(q_final_rad)
    out = {k: [] for k in STEP}
    after = t >= step_time_s
    for j in range(q.shape[1]):
        h = q1[j] - q0[j]
        if abs(h) < 1e-12:
            for k in STEP:
                out[k].append(None)
            continue
        y = (q[after, j] - q0[j]) / h          # normalised: 0 -> 1
        tt = t[after] - step_time_s
        i10 = np.argmax(y >= 0.1) if np.any(y >= 0.1) else None
        i90 = np.argmax(y >= 0.9) if np.any(y >= 0.9) else None
        out["rise_time_s"].append(float(tt[i90] - tt[i10]) if i10 is not None and i90 is not None else None)
        outside = np.abs(y - 1.0) > 0.02
        if not outside.any():
            settle = 0.0
        elif outside[-1]:
            settle = None
        else:
            settle = float(tt[len(y) - np.argmax(outside[::-1])])
        out["settling_time_s"].append(settle)
        out["overshoot_pct"].append(float(max(0.0, y.max() - 1.0) * 100))
        out["undershoot_pct"].append(float(max(0.0, -y.min()) * 100))
    return out


def cartesian_metrics(p_m, p_des_m) -> dict:
    d = np.asarray(p_m) - np.asarray(p_des_m)
    sq = (d**2).sum(axis=-1)
    return {
        "eq41_as_printed_mean_m": float(np.mean(np.sqrt(sq) / 3.0)),
        "cartesian_rms_m": float(np.sqrt(np.mean(sq) / 3.0)),
    }


# --- the online accumulator (runs that keep no trajectories) ----------------------------------

#: the metrics :func:`finish_sums` gives: every tracking and Cartesian metric and a step's figures
ONLINE = ("rms_rad", "max_abs_error_rad", "iae_rad_s", "ise_rad2_s", "itae_rad_s2", "control_energy_nm2_s",
          "chattering_nm_per_s", "saturation_fraction", "rms_per_joint_rad", "max_abs_error_per_joint_rad",
          "itae_per_joint_rad_s2", "eq41_as_printed_mean_m", "cartesian_rms_m", *STEP)
#: the online metrics that are one value per joint (lists in a study's table)
ONLINE_PER_JOINT = ("rms_per_joint_rad", "max_abs_error_per_joint_rad", "itae_per_joint_rad_s2", *STEP)


class MetricSums(NamedTuple):
    """Running sums of one run, advanced tick by tick by :func:`accumulate` (compiled code calls it).

    ``joint`` (5, n): sum e^2, max |e|, sum t |e|, sum |tau_k - tau_k-1|, tau of the last tick;
    ``total`` (7,): sum over joints of |e|, sum t |e|, sum tau^2, saturated samples,
    sum |p - p_d|^2, ticks, sum |p - p_d| / 3;
    ``step`` (9, n), a step's figures (:func:`step_metrics` online): q before the step (rad), the
    step h (rad; 0: the joint does not step), the step time (s), the first t - t_step with
    y >= 0.1 and with y >= 0.9 (s; NaN: not yet), the settling time so far (s), min y, max y,
    and whether the last sample was outside the 2 % band (1/0); y = (q - q0) / h.
    """
    joint: np.ndarray
    total: np.ndarray
    step: np.ndarray


def new_sums(n_joints: int, step: tuple | None = None) -> MetricSums:
    """Empty sums; ``step`` = (q before the step rad (n,), q after it rad (n,), step time s) makes
    the step figures of :data:`STEP` online too (without it they are None)."""
    st = np.zeros((9, n_joints))
    st[3:5] = np.nan
    st[6], st[7] = np.inf, -np.inf
    if step is not None:
        q0, q1, t_step = step
        st[0] = q0
        h = np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
        st[1] = np.where(np.abs(h) < 1e-12, 0.0, h)
        st[2] = t_step
    return MetricSums(np.zeros((5, n_joints)), np.zeros(7), st)


@numba.njit(cache=True, nogil=True)
def accumulate(sums, t_s, q, q_des, tau, tip, tip_des, limit):
    """Add one tick at time ``t_s`` (s): joint angles q and q_des (rad, (n,)), commanded torque tau
    (N m, (n,)), tool point and its reference (m, (3,)), torque limits (N m, (n,))."""
    J, T, S = sums.joint, sums.total, sums.step
    n = q.shape[0]
    s_abs = 0.0
    for i in range(n):
        e = q[i] - q_des[i]
        J[0, i] += e * e
        a = abs(e)
        if a > J[1, i]:
            J[1, i] = a
        J[2, i] += t_s * a
        s_abs += a
        T[2] += tau[i] * tau[i]
        if abs(tau[i]) >= limit[i] * (1 - 1e-12):
            T[3] += 1.0
        if T[5] > 0.0:
            J[3, i] += abs(tau[i] - J[4, i])
        J[4, i] = tau[i]
        h = S[1, i]
        if h != 0.0 and t_s >= S[2, i]:                 # a step's figures (step_metrics, online)
            y = (q[i] - S[0, i]) / h
            tt = t_s - S[2, i]
            if np.isnan(S[3, i]) and y >= 0.1:
                S[3, i] = tt
            if np.isnan(S[4, i]) and y >= 0.9:
                S[4, i] = tt
            outside = abs(y - 1.0) > 0.02
            if not outside and S[8, i] == 1.0:
                S[5, i] = tt                             # the first sample after the last one outside
            S[8, i] = 1.0 if outside else 0.0
            S[6, i] = min(S[6, i], y)
            S[7, i] = max(S[7, i], y)
    T[0] += s_abs
    T[1] += t_s * s_abs
    sq = 0.0
    for j in range(tip.shape[0]):
        d = tip[j] - tip_des[j]
        T[4] += d * d
        sq += d * d
    T[6] += np.sqrt(sq) / 3.0
    T[5] += 1.0


def finish_sums(sums: MetricSums, dt_s: float) -> dict:
    """The metrics (names and meanings of :data:`ALL_METRICS`, the keys of :data:`ONLINE`) of a
    run from its sums; equal to :func:`tracking_metrics` and :func:`cartesian_metrics` of the
    recorded run up to the order of summation (tested)."""
    J, T = sums.joint, sums.total
    n = J.shape[1]
    ticks = max(T[5], 1.0)
    duration = max(T[5] * dt_s, dt_s)
    return {
        "rms_rad": float(np.sqrt(J[0].sum() / (ticks * n))),
        "max_abs_error_rad": float(J[1].max()),
        "iae_rad_s": float(T[0] * dt_s),
        "ise_rad2_s": float(J[0].sum() * dt_s),
        "itae_rad_s2": float(T[1] * dt_s),
        "control_energy_nm2_s": float(T[2] * dt_s),
        "chattering_nm_per_s": float(J[3].sum() / duration),
        "saturation_fraction": float(T[3] / (ticks * n)),
        "rms_per_joint_rad": np.sqrt(J[0] / ticks).tolist(),
        "max_abs_error_per_joint_rad": J[1].tolist(),
        "itae_per_joint_rad_s2": (J[2] * dt_s).tolist(),
        "eq41_as_printed_mean_m": float(T[6] / ticks),
        "cartesian_rms_m": float(np.sqrt(T[4] / ticks / 3.0)),
    } | _finish_step(sums.step)


def _finish_step(S: np.ndarray) -> dict:
    """The step figures from the step sums, as :func:`step_metrics` gives them (None where a
    joint does not step, never reached 90 % or ends outside the band)."""
    out = {k: [] for k in STEP}
    for i in range(S.shape[1]):
        if S[1, i] == 0.0 or not np.isfinite(S[6, i]):
            for k in STEP:
                out[k].append(None)
            continue
        rise = S[4, i] - S[3, i]
        out["rise_time_s"].append(None if np.isnan(rise) else float(rise))
        out["settling_time_s"].append(None if S[8, i] == 1.0 else float(S[5, i]))
        out["overshoot_pct"].append(float(max(0.0, S[7, i] - 1.0) * 100))
        out["undershoot_pct"].append(float(max(0.0, -S[6, i]) * 100))
    return out
