"""Computed-torque control with PD (the nominal part of ISMC, eq. 3.51, alone).

    tau = M0(q) (ddq_d - Kd de - Kp e) + N0(q, dq)

With a perfect model the error obeys  e'' + Kd e' + Kp e = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from afismc.config import param, per_joint
from afismc.controllers.base import Controller, mass_times
from afismc.jit import numba
from afismc.signals import TAU_NOMINAL


@dataclass(frozen=True)
class CTCConfig:
    """PD gains of the computed-torque law, one value for every joint or one per joint."""
    kp_per_s2: tuple[float, ...] = param((400.0,), ge=0.0, doc="position gain Kp (natural frequency^2), 1/s^2")
    kd_per_s: tuple[float, ...] = param((40.0,), ge=0.0, doc="velocity gain Kd (2 zeta omega), 1/s")


class CTCParams(NamedTuple):
    kp_per_s2: np.ndarray
    kd_per_s: np.ndarray


@numba.njit(cache=True, nogil=True)
def ctc_law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, p, st, out):
    """tau = M0 (ddq_d - Kd de - Kp e) + N0 for rows r0..r1; out: tau, tau_nominal."""
    n = q.shape[1]
    v = np.empty(n)
    for r in range(r0, r1):
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            de = dq[r, i] - dq_d[r, i]
            v[i] = ddq_d[r, i] - p.kd_per_s[i] * de - p.kp_per_s2[i] * e
        for i in range(n):
            tau = mass_times(M0, r, i, v, n) + N0[r, i]
            out[0, r, i] = tau
            out[1, r, i] = tau


class CTC(Controller):
    """Computed-torque control (eq. 3.51 with PD); signal tau_nominal (N m)."""
    name = "ctc"
    Config = CTCConfig
    SIGNAL_UNITS = {TAU_NOMINAL: "N m"}
    MODEL = "full"
    law = staticmethod(ctc_law)
    TUNABLE = {"kp_per_s2": "gain", "kd_per_s": "gain"}

    @staticmethod
    def params(config, context):
        n = context.n_joints
        return CTCParams(kp_per_s2=per_joint(config.kp_per_s2, n, "kp_per_s2"),
                         kd_per_s=per_joint(config.kd_per_s, n, "kd_per_s"))

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d):
        p = self.params_tuple
        e, de = q - q_d, dq - dq_d
        b = self.ctx.belief
        v = ddq_d - p.kd_per_s * de - p.kp_per_s2 * e
        tau = np.einsum("...ij,...j->...i", b.mass_matrix(q), v) + b.bias(q, dq)
        self.signals[TAU_NOMINAL][...] = tau
        return self.tick_done(tau)
