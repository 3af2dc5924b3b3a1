"""Tracking metrics (thesis Chapter 4 and the usual ones), from a run's arrays.

Errors are e = q - q_d in rad, sampled at the control ticks t_k = k dt; integrals are sums
times dt (rectangle rule, the same rule the controllers integrate with).
"""

from __future__ import annotations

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
