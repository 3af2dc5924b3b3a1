"""Classic sliding mode control (with a reaching phase), the thesis's point of departure.

    s = de + lambda e
    tau = M0(q) (ddq_d - lambda de) + N0(q, dq) - K sat(s / phi)     (or K sign(s))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from afismc.config import param, per_joint
from afismc.controllers.base import Controller, mass_times, sat
from afismc.jit import numba
from afismc.signals import TAU_NOMINAL, TAU_SWITCHING, S


@dataclass(frozen=True)
class SMCConfig:
    """Sliding surface slope, switching gain and boundary layer, per joint or one for all."""
    lambda_per_s: tuple[float, ...] = param((20.0,), gt=0.0, doc="slope lambda of s = de + lambda e, 1/s")
    gain_nm: tuple[float, ...] = param((20.0,), ge=0.0, doc="switching gain K, N m")
    boundary_layer_rad_s: tuple[float, ...] = param((0.1,), ge=1e-6, doc="boundary layer phi, rad/s (units of s)")
    switching: Literal["sat", "sign"] = param("sat", doc="sat(s/phi) or sign(s)")


class SMCParams(NamedTuple):
    lambda_per_s: np.ndarray
    gain_nm: np.ndarray
    phi_rad_s: np.ndarray
    sign: bool


@numba.njit(cache=True, nogil=True)
def smc_law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, p, st, out):
    """The SMC law for rows r0..r1; out: tau, s, tau_nominal, tau_switching."""
    n = q.shape[1]
    v = np.empty(n)
    for r in range(r0, r1):
        for i in range(n):
            de = dq[r, i] - dq_d[r, i]
            v[i] = ddq_d[r, i] - p.lambda_per_s[i] * de
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            de = dq[r, i] - dq_d[r, i]
            s = de + p.lambda_per_s[i] * e
            tau0 = mass_times(M0, r, i, v, n) + N0[r, i]
            if p.sign:
                u = 0.0 if s == 0.0 else (1.0 if s > 0.0 else -1.0)
            else:
                u = min(1.0, max(-1.0, s / p.phi_rad_s[i]))
            tau1 = -p.gain_nm[i] * u
            out[0, r, i] = tau0 + tau1
            out[1, r, i] = s
            out[2, r, i] = tau0
            out[3, r, i] = tau1


class SMC(Controller):
    """Classic SMC; signals s (rad/s), tau_nominal and tau_switching (N m)."""
    name = "smc"
    Config = SMCConfig
    SIGNAL_UNITS = {S: "rad/s", TAU_NOMINAL: "N m", TAU_SWITCHING: "N m"}
    MODEL = "full"
    law = staticmethod(smc_law)
    TUNABLE = {"lambda_per_s": "gain", "gain_nm": "gain"}

    @staticmethod
    def params(config, context):
        n = context.n_joints
        return SMCParams(lambda_per_s=per_joint(config.lambda_per_s, n, "lambda_per_s"),
                         gain_nm=per_joint(config.gain_nm, n, "gain_nm"),
                         phi_rad_s=per_joint(config.boundary_layer_rad_s, n, "boundary_layer_rad_s"),
                         sign=config.switching == "sign")

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d):
        p = self.params_tuple
        e, de = q - q_d, dq - dq_d
        s = de + p.lambda_per_s * e
        b = self.ctx.belief
        tau0 = np.einsum("...ij,...j->...i", b.mass_matrix(q), ddq_d - p.lambda_per_s * de) + b.bias(q, dq)
        u = np.sign(s) if p.sign else sat(s / p.phi_rad_s)
        tau1 = -p.gain_nm * u
        self.signals[S][...] = s
        self.signals[TAU_NOMINAL][...] = tau0
        self.signals[TAU_SWITCHING][...] = tau1
        return self.tick_done(tau0 + tau1)
