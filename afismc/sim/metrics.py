"""Tracking metrics (thesis Chapter 4 and the usual ones): from a run's arrays, or online.

Errors are e = q - q_d in rad, sampled at the control ticks t_k = k dt; integrals are sums
times dt (rectangle rule, the same rule the controllers integrate with).  Every metric is
computed once per run, one of two ways: a single recorded run (``afismc run``) from its arrays
(:func:`tracking_metrics`, :func:`cartesian_metrics`, :func:`step_metrics`), a run of a batch (a
study, tuning, the viewer's re-simulation) tick by tick (:func:`accumulate`, :func:`finish_sums`),
tested against the array definitions (equal up to the order of summation, a few ulp).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from afismc.jit import numba

#: a run that holds a motor at its torque limit in more than this fraction of its (tick, joint)
#: samples is marked ``saturated``, not plain ``ok``: it did not diverge, but what it tracked is the
#: limit's doing as much as the law's (the claims matrix calls such a cell unfair at the same 5 %)
SATURATED_FRACTION = 0.05


def run_status(ok: bool, saturation_fraction: float | None) -> str:
    """``"failed"`` (diverged), ``"saturated"`` (see :data:`SATURATED_FRACTION`) or ``"ok"``."""
    if not ok:
        return "failed"
    return "saturated" if (saturation_fraction or 0.0) > SATURATED_FRACTION else "ok"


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
    out: dict[str, list] = {k: [] for k in STEP}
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


#: the rows of MetricSums.joint (per joint): sum e^2, max |e|, sum t |e|, sum |tau_k - tau_k-1|,
#: the last tick's tau
J_SQ_ERR, J_MAX_ABS_ERR, J_T_ABS_ERR, J_TAU_VARIATION, J_LAST_TAU = range(5)
#: the slots of MetricSums.total: sum over joints of |e|, of t |e|, of tau^2, saturated samples,
#: sum |p - p_d|^2, ticks, sum |p - p_d| / 3
T_ABS_ERR, T_T_ABS_ERR, T_TAU_SQ, T_SATURATED, T_TIP_SQ, T_TICKS, T_TIP_EQ41 = range(7)
#: the rows of MetricSums.step (per joint): q before the step, the step h, the step time, the first
#: t - t_step with y >= 0.1 and with y >= 0.9, the settling time so far, min y, max y, outside the band
S_Q0, S_H, S_T_STEP, S_T10, S_T90, S_SETTLE, S_Y_MIN, S_Y_MAX, S_OUTSIDE = range(9)


class MetricSums(NamedTuple):
    """Running sums of one run, advanced tick by tick by :func:`accumulate` (compiled code calls it):
    ``joint`` (5, n), its rows named ``J_*``; ``total`` (7,), its slots ``T_*``; ``step`` (9, n), a
    step's figures (:func:`step_metrics` online), its rows ``S_*`` (y = (q - q0) / h; NaN: not yet).
    """
    joint: np.ndarray
    total: np.ndarray
    step: np.ndarray


def new_sums(n_joints: int, step: tuple | None = None) -> MetricSums:
    """Empty sums; ``step`` = (q before the step rad (n,), q after it rad (n,), step time s) makes
    the step figures of :data:`STEP` online too (without it they are None)."""
    st = np.zeros((9, n_joints))
    st[S_T10:S_T90 + 1] = np.nan
    st[S_Y_MIN], st[S_Y_MAX] = np.inf, -np.inf
    if step is not None:
        q0, q1, t_step = step
        st[S_Q0] = q0
        h = np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
        st[S_H] = np.where(np.abs(h) < 1e-12, 0.0, h)
        st[S_T_STEP] = t_step
    return MetricSums(np.zeros((5, n_joints)), np.zeros(7), st)


def no_sums() -> MetricSums:
    """Sums of no joint: the tick accumulates nothing (a recorded run computes its metrics once,
    from its arrays)."""
    return MetricSums(np.zeros((5, 0)), np.zeros(7), np.zeros((9, 0)))


@numba.njit(cache=True, nogil=True)
def accumulate(sums, t_s, q, q_des, tau, tip, tip_des, limit):
    """Add one tick at time ``t_s`` (s): joint angles q and q_des (rad, (n,)), commanded torque tau
    (N m, (n,)), tool point and its reference (m, (3,)), torque limits (N m, (n,))."""
    J, T, S = sums.joint, sums.total, sums.step
    n = q.shape[0]
    s_abs = 0.0
    for i in range(n):
        e = q[i] - q_des[i]
        J[J_SQ_ERR, i] += e * e
        a = abs(e)
        if a > J[J_MAX_ABS_ERR, i]:
            J[J_MAX_ABS_ERR, i] = a
        J[J_T_ABS_ERR, i] += t_s * a
        s_abs += a
        T[T_TAU_SQ] += tau[i] * tau[i]
        if abs(tau[i]) >= limit[i] * (1 - 1e-12):
            T[T_SATURATED] += 1.0
        if T[T_TICKS] > 0.0:
            J[J_TAU_VARIATION, i] += abs(tau[i] - J[J_LAST_TAU, i])
        J[J_LAST_TAU, i] = tau[i]
        h = S[S_H, i]
        if h != 0.0 and t_s >= S[S_T_STEP, i]:                 # a step's figures (step_metrics, online)
            y = (q[i] - S[S_Q0, i]) / h
            tt = t_s - S[S_T_STEP, i]
            if np.isnan(S[S_T10, i]) and y >= 0.1:
                S[S_T10, i] = tt
            if np.isnan(S[S_T90, i]) and y >= 0.9:
                S[S_T90, i] = tt
            outside = abs(y - 1.0) > 0.02
            if not outside and S[S_OUTSIDE, i] == 1.0:
                S[S_SETTLE, i] = tt                             # the first sample after the last one outside
            S[S_OUTSIDE, i] = 1.0 if outside else 0.0
            S[S_Y_MIN, i] = min(S[S_Y_MIN, i], y)
            S[S_Y_MAX, i] = max(S[S_Y_MAX, i], y)
    T[T_ABS_ERR] += s_abs
    T[T_T_ABS_ERR] += t_s * s_abs
    sq = 0.0
    for j in range(tip.shape[0]):
        d = tip[j] - tip_des[j]
        T[T_TIP_SQ] += d * d
        sq += d * d
    T[T_TIP_EQ41] += np.sqrt(sq) / 3.0
    T[T_TICKS] += 1.0


def finish_sums(sums: MetricSums, dt_s: float) -> dict:
    """The metrics (names and meanings of :data:`ALL_METRICS`, the keys of :data:`ONLINE`) of a
    run from its sums; equal to :func:`tracking_metrics` and :func:`cartesian_metrics` of the
    recorded run up to the order of summation (tested)."""
    J, T = sums.joint, sums.total
    n = J.shape[1]
    ticks = max(T[T_TICKS], 1.0)
    duration = max(T[T_TICKS] * dt_s, dt_s)
    return {
        "rms_rad": float(np.sqrt(J[J_SQ_ERR].sum() / (ticks * n))),
        "max_abs_error_rad": float(J[J_MAX_ABS_ERR].max()),
        "iae_rad_s": float(T[T_ABS_ERR] * dt_s),
        "ise_rad2_s": float(J[J_SQ_ERR].sum() * dt_s),
        "itae_rad_s2": float(T[T_T_ABS_ERR] * dt_s),
        "control_energy_nm2_s": float(T[T_TAU_SQ] * dt_s),
        "chattering_nm_per_s": float(J[J_TAU_VARIATION].sum() / duration),
        "saturation_fraction": float(T[T_SATURATED] / (ticks * n)),
        "rms_per_joint_rad": np.sqrt(J[J_SQ_ERR] / ticks).tolist(),
        "max_abs_error_per_joint_rad": J[J_MAX_ABS_ERR].tolist(),
        "itae_per_joint_rad_s2": (J[J_T_ABS_ERR] * dt_s).tolist(),
        "eq41_as_printed_mean_m": float(T[T_TIP_EQ41] / ticks),
        "cartesian_rms_m": float(np.sqrt(T[T_TIP_SQ] / ticks / 3.0)),
    } | _finish_step(sums.step)


def _finish_step(S: np.ndarray) -> dict:
    """The step figures from the step sums, as :func:`step_metrics` gives them (None where a
    joint does not step, never reached 90 % or ends outside the band)."""
    out: dict[str, list] = {k: [] for k in STEP}
    for i in range(S.shape[1]):
        if S[S_H, i] == 0.0 or not np.isfinite(S[S_Y_MIN, i]):
            for k in STEP:
                out[k].append(None)
            continue
        rise = S[S_T90, i] - S[S_T10, i]
        out["rise_time_s"].append(None if np.isnan(rise) else float(rise))
        out["settling_time_s"].append(None if S[S_OUTSIDE, i] == 1.0 else float(S[S_SETTLE, i]))
        out["overshoot_pct"].append(float(max(0.0, S[S_Y_MAX, i] - 1.0) * 100))
        out["undershoot_pct"].append(float(max(0.0, -S[S_Y_MIN, i]) * 100))
    return out
