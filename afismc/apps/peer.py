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
