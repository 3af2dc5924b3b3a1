"""The peer: what a user would write for one AFISMC tick without this project, timed by ``make bench``.

A Python loop over ``mujoco.mj_step`` on the planar arm's MJCF, scikit-fuzzy's
``ControlSystemSimulation`` for FIS-1 and FIS-2 (one call per joint and tick), the thesis's
analytic model (Appendix 1, corrected; c from the Christoffel symbols) in plain numpy, and the law
of the default reading written out: FIS-2 schedules Kp and Ki (eq. 3.51), filtered at the loop's
time constant; the integrated surface (eq. 3.52); phi raised by the discrete stability rule; FIS-1
as the switching function (eq. 3.55).  Nothing of afismc's compiled code is used; the fuzzy sets
come from :func:`afismc.controllers.fuzzy.to_skfuzzy`, the reference, gains and scales from the case, so that
its torques can be checked against the compiled tick's (to 1e-6 N m, tested).
"""

from __future__ import annotations

import time
from typing import Any

import mujoco
import numpy as np

from afismc.config import per_joint
from afismc.controllers import fuzzy
from afismc.robots import MODELS_DIR
from afismc.sim.case import CaseConfig, initial_state, reference_arrays


def _model(q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M(q) (kg m^2) and N(q, dq) = c + g (N m) of the planar arm, Appendix 1 corrected."""
    c1, c2, c3 = np.cos(q)
    s2, s3 = np.sin(q[1]), np.sin(q[2])
    c12, c123, c23, s23 = np.cos(q[0] + q[1]), np.cos(q.sum()), np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
    M = np.array([[1.65 + 0.12 * c2 + 0.04 * c23 + 0.04 * c3, 1.06 + 0.06 * c2 + 0.02 * c23 + 0.04 * c3,
                   0.51 + 0.02 * c23 + 0.02 * c3],
                  [0.0, 1.06 + 0.04 * c3, 0.51 + 0.02 * c3],
                  [0.0, 0.0, 0.51]])
    M = np.triu(M) + np.triu(M, 1).T
    dM = np.zeros((3, 3, 3))                           # dM[k] = dM/dq_k
    dM[1] = [[-0.12 * s2 - 0.04 * s23, -0.06 * s2 - 0.02 * s23, -0.02 * s23],
             [-0.06 * s2 - 0.02 * s23, 0.0, 0.0], [-0.02 * s23, 0.0, 0.0]]
    dM[2] = [[-0.04 * s23 - 0.04 * s3, -0.02 * s23 - 0.04 * s3, -0.02 * s23 - 0.02 * s3],
             [-0.02 * s23 - 0.04 * s3, -0.04 * s3, -0.02 * s3], [-0.02 * s23 - 0.02 * s3, -0.02 * s3, 0.0]]
    coriolis = np.einsum("kij,j,k->i", dM, dq, dq) - 0.5 * np.einsum("ijk,j,k->i", dM, dq, dq)
    g = np.array([4.905 * c1 + 2.943 * c12 + 0.981 * c123, 2.943 * c12 + 0.981 * c123, 0.981 * c123])
    return M, coriolis + g


def peer_run(case: CaseConfig, n_ticks: int) -> tuple[np.ndarray, float]:
    """(torques of the first ``n_ticks`` ticks, N m, (n_ticks, 3); seconds per tick) of the peer on
    ``case`` (AFISMC of the planar arm, corrected belief, no uncertainty, the default reading)."""
    from skfuzzy import control as ctrl

    c: Any = case.controller_params               # AFISMC's Config
    if (case.controller, case.plant.model, case.belief, c.fis2_sign, c.sliding_surface, c.gain_filter,
            c.phi_rule, c.fis2_targets) != ("afismc", "planar3", "corrected", "project", "integrated", "loop",
                                            "discrete_stability", "as_named"):
        raise ValueError("the peer is written for AFISMC's default reading on the planar arm, corrected belief")
    n, dt = 3, case.control_period_s
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "planar3.xml"))
    d = mujoco.MjData(m)
    q_d, dq_d, ddq_d = reference_arrays(case.reference, case.n_steps, dt, n)
    d.qpos[:], d.qvel[:] = initial_state(case, q_d, dq_d)
    u = c.universe
    f1, f2 = fuzzy.fis1(u, u), fuzzy.fis2(u, u, u, u)
    sim1 = ctrl.ControlSystemSimulation(fuzzy.to_skfuzzy(f1)[0])
    sim2 = ctrl.ControlSystemSimulation(fuzzy.to_skfuzzy(f2)[0])

    def fis1(x):
        sim1.input["in0"] = min(u.hi, max(u.lo, x))
        sim1.compute()
        return sim1.output["out0"]
    kp0, ki0 = per_joint(c.kp_per_s, n, "kp"), per_joint(c.ki_per_s2, n, "ki")
    gamma, phi0 = per_joint(c.gamma_nm, n, "gamma"), per_joint(c.phi_rad_s, n, "phi")
    e_gain, de_gain = u.hi / per_joint(c.e_scale_rad, n, "e"), u.hi / per_joint(c.de_scale_rad_s, n, "de")
    alpha = dt / (1.0 / np.sqrt(ki0) + dt)
    f1_max, h = fis1(u.hi), 1e-6 * u.hi
    slope = (fis1(h) - fis1(-h)) / (2 * h) * u.hi / f1_max
    limit = 50.0
    z, e0, de0, e_prev, kp_f, ki_f = (np.zeros(n) for _ in range(6))
    out = np.empty((n_ticks, n))
    t0 = time.perf_counter()
    for k in range(n_ticks):
        q, dq = d.qpos.copy(), d.qvel.copy()
        e, de = q - q_d[k], dq - dq_d[k]
        if k == 0:
            e0[:], de0[:], e_prev[:], kp_f[:], ki_f[:] = e, de, e, kp0, ki0
        M, N = _model(q, dq)
        inv = 1.0 / np.linalg.svd(M, compute_uv=False)[-1]
        tau = np.empty(n)
        for i in range(n):
            sim2.input["in0"] = min(u.hi, max(u.lo, e[i] * e_gain[i]))
            sim2.input["in1"] = min(u.hi, max(u.lo, de[i] * de_gain[i]))
            sim2.compute()
            y_kp = (sim2.output["out0"] - u.lo) / (u.hi - u.lo)
            y_ki = (sim2.output["out1"] - u.lo) / (u.hi - u.lo)
            kp_f[i] += alpha[i] * (kp0[i] * (1 - c.spread_kp + 2 * c.spread_kp * y_kp) - kp_f[i])
            ki_f[i] += alpha[i] * (ki0[i] * (1 - c.spread_ki + 2 * c.spread_ki * y_ki) - ki_f[i])
        v = ddq_d[k] - kp_f * de - ki_f * e                               # (3.51)
        z += kp_f * (e - e_prev)                                          # (3.52)
        s = de - de0 + z
        z += ki_f * e * dt
        e_prev[:] = e
        tau0 = M @ v + N
        for i in range(n):
            phi = max(phi0[i], dt * inv * gamma[i] * slope / c.loop_gain_max)
            tau[i] = tau0[i] - gamma[i] * fis1(s[i] * u.hi / phi) / f1_max    # (3.55), (3.60)
        tau = np.clip(tau, -limit, limit)
        out[k] = tau
        d.ctrl[:] = tau
        mujoco.mj_step(m, d)
    return out, (time.perf_counter() - t0) / n_ticks


# --- the peers a user would really write: ISMC without fuzzy systems -------------------------------
# Issue #28: against scikit-fuzzy's per-tick ControlSystemSimulation any compiled code wins by
# thousands; what a control engineer would write for ISMC is a numpy law in a Python loop over
# mj_step (the belief analytic, or read from MuJoCo), or the continuous closed loop integrated by
# scipy's solve_ivp or python-control's input_output_response.  Each is written here as such a user
# would, for ISMC's default reading on the planar arm (the integrated surface, eq. 3.52; sat(s/phi),
# eq. 3.59; tau = M0 v + N0 + tau_1, eqs. 3.51 and 3.60).

def _ismc_gains(case: CaseConfig):
    c: Any = case.controller_params               # ISMC's Config
    if (case.controller, case.plant.model, case.belief, c.sliding_surface, c.switching, c.phi_rule,
            c.believed_delay_s) != ("ismc", "planar3", "corrected", "integrated", "sat", "discrete_stability", 0.0):
        raise ValueError("the ISMC peers are written for ISMC's default reading on the planar arm, corrected belief")
    n = 3
    return (per_joint(c.kp_per_s, n, "kp"), per_joint(c.ki_per_s2, n, "ki"), per_joint(c.gamma_nm, n, "gamma"),
            per_joint(c.phi_rad_s, n, "phi"), c.loop_gain_max)


def numpy_ismc_run(case: CaseConfig, n_ticks: int, belief: str = "analytic") -> tuple[np.ndarray, float]:
    """(torques N m (n_ticks, 3), seconds a tick) of ISMC in numpy in a Python loop over
    ``mujoco.mj_step``, the belief ``"analytic"`` (:func:`_model`, Appendix 1 corrected) or
    ``"mujoco"`` (M from ``mj_fullM``, N = ``qfrc_bias`` after ``mj_forward``: the plant's own model)."""
    kp, ki, gamma, phi0, loop_max = _ismc_gains(case)
    n, dt = 3, case.control_period_s
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "planar3.xml"))
    d = mujoco.MjData(m)
    q_d, dq_d, ddq_d = reference_arrays(case.reference, case.n_steps, dt, n)
    d.qpos[:], d.qvel[:] = initial_state(case, q_d, dq_d)
    z, e0, de0, e_prev = (np.zeros(n) for _ in range(4))
    M = np.zeros((m.nv, m.nv))
    out = np.empty((n_ticks, n))
    t0 = time.thread_time()
    for k in range(n_ticks):
        q, dq = d.qpos.copy(), d.qvel.copy()
        e, de = q - q_d[k], dq - dq_d[k]
        if k == 0:
            e0[:], de0[:], e_prev[:] = e, de, e
        if belief == "analytic":
            M, N = _model(q, dq)
        else:
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, M)
            N = d.qfrc_bias.copy()
        z += kp * (e - e_prev)                                            # (3.52)
        s = de - de0 + z
        z += ki * e * dt
        e_prev[:] = e
        phi = np.maximum(phi0, dt * gamma / np.linalg.svd(M, compute_uv=False)[-1] / loop_max)
        tau = M @ (ddq_d[k] - kp * de - ki * e) + N - gamma * np.clip(s / phi, -1.0, 1.0)   # (3.51), (3.59)
        out[k] = tau = np.clip(tau, -50.0, 50.0)
        d.ctrl[:] = tau
        mujoco.mj_step(m, d)
    return out, (time.thread_time() - t0) / n_ticks


def _continuous_loop(case: CaseConfig):
    """The closed loop in continuous time, x = (q, dq, w = integral of e): (x0, f(t, x)), the plant the
    analytic model (the MJCF's own dynamics, which a user without MuJoCo would integrate), the law
    ISMC with phi fixed and the ramp's closed form."""
    kp, ki, gamma, phi, _ = _ismc_gains(case)
    ref = case.reference
    if ref.kind != "ramp":
        raise ValueError("the continuous peers are written for the ramp reference")
    q0r, rate = per_joint(ref.q0_rad, 3, "q0"), per_joint(ref.rate_rad_s, 3, "rate")
    q_d, dq_d, _ = reference_arrays(ref, case.n_steps, case.control_period_s, 3)
    q0, dq0 = initial_state(case, q_d, dq_d)
    e0, de0 = q0 - q0r, dq0 - rate

    def f(t, x):
        q, dq, w = x[:3], x[3:6], x[6:]
        e, de = q - (q0r + rate * t), dq - rate
        M, N = _model(q, dq)
        s = de - de0 + kp * (e - e0) + ki * w
        tau = np.clip(M @ (-kp * de - ki * e) + N - gamma * np.clip(s / phi, -1.0, 1.0), -50.0, 50.0)
        return np.concatenate([dq, np.linalg.solve(M, tau - N), e])
    return np.concatenate([q0, dq0, np.zeros(3)]), f


def solve_ivp_run(case: CaseConfig, duration_s: float) -> tuple[np.ndarray, float]:
    """(final state, seconds per simulated ms) of the continuous closed loop by scipy's
    ``solve_ivp`` (RK45, rtol 1e-8, atol 1e-10, output every control period)."""
    from scipy.integrate import solve_ivp

    x0, f = _continuous_loop(case)
    t_eval = np.arange(0.0, duration_s, case.control_period_s)
    t0 = time.thread_time()
    sol = solve_ivp(f, (0.0, duration_s), x0, method="RK45", t_eval=t_eval, rtol=1e-8, atol=1e-10)
    return sol.y[:, -1], (time.thread_time() - t0) / (duration_s * 1e3)


def python_control_run(case: CaseConfig, duration_s: float) -> tuple[np.ndarray, float]:
    """(final state, seconds per simulated ms) of the same closed loop as a python-control
    ``NonlinearIOSystem`` simulated by ``input_output_response`` (its solve_ivp, the same tolerances)."""
    import control

    x0, f = _continuous_loop(case)
    sys = control.nlsys(lambda t, x, u, params: f(t, x), None, inputs=0, outputs=9, states=9)
    t = np.arange(0.0, duration_s, case.control_period_s)
    t0 = time.thread_time()
    resp = control.input_output_response(sys, t, 0, x0, solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})
    return resp.states[:, -1], (time.thread_time() - t0) / (duration_s * 1e3)
