"""Integral sliding mode control, thesis §3.2.1 (eqs. 3.51-3.60).

With e = q - q_d, de = dq - dq_d and the belief's M0, N0 = C0 dq + g0:

    tau_0 = M0(q) (ddq_d - Kp de - Ki e) + N0(q, dq)                        (3.51)
    s     = de + Kp e + Ki int_0^t e dt - de(0) - Kp e(0)                   (3.53, 3.59)
    tau_1 = -Gamma sat(s / phi)                                             (3.55 with 3.59's sat)
    tau   = tau_0 + tau_1                                                   (3.60)

s(0) = 0 by construction, and with a perfect model ds/dt = e'' + Kp e' + Ki e = 0 under tau_0:
there is no reaching phase; tau_1 acts only on what the model gets wrong.  Kp (1/s) and Ki
(1/s^2) are positive diagonal; the nominal error dynamics are e'' + Kp e' + Ki e = 0.

The integral is the rectangle rule over ticks (int_e advances by e dt after each call).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..config import param, per_joint
from .base import Controller, sat


@dataclass(frozen=True)
class ISMCConfig:
    kp_per_s: tuple[float, ...] = param((40.0,), gt=0.0, doc="Kp of eqs. 3.51/3.53 (multiplies de)")
    ki_per_s2: tuple[float, ...] = param((400.0,), gt=0.0, doc="Ki of eqs. 3.51/3.53 (multiplies e)")
    gamma_nm: tuple[float, ...] = param((20.0,), ge=0.0, doc="switching gain Gamma")
    phi_rad_s: tuple[float, ...] = param((0.25,), gt=0.0, doc="boundary layer phi, in units of s")
    switching: Literal["sat", "sign"] = "sat"


class ISMC(Controller):
    name = "ismc"
    Config = ISMCConfig
    SIGNALS = ("s", "tau_nominal", "tau_switching", "kp", "ki")

    def __init__(self, config, context):
        n = context.n_joints
        self.kp0 = per_joint(config.kp_per_s, n, "kp_per_s")
        self.ki0 = per_joint(config.ki_per_s2, n, "ki_per_s2")
        self.gamma = per_joint(config.gamma_nm, n, "gamma_nm")
        self.phi = per_joint(config.phi_rad_s, n, "phi_rad_s")
        super().__init__(config, context)

    def _reset_state(self):
        self.int_e = np.zeros((self.batch, self.n))      # int_0^t e dt, rad s
        self.e0 = np.zeros((self.batch, self.n))         # e(0), rad
        self.de0 = np.zeros((self.batch, self.n))        # de(0), rad/s

    # hooks that AFISMC replaces -------------------------------------------------------------
    def gains(self, e: np.ndarray, de: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Ki) for this tick: constant for ISMC."""
        return np.broadcast_to(self.kp0, e.shape), np.broadcast_to(self.ki0, e.shape)

    def switching(self, s: np.ndarray) -> np.ndarray:
        """The bounded switching function u(s) in [-1, 1]: sat(s/phi) or sign(s)."""
        if self.config.switching == "sign":
            return np.sign(s)
        return sat(s / self.phi)

    # the law ----------------------------------------------------------------------------------
    def _law(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        if self.ticks == 0:
            self.e0[...] = e
            self.de0[...] = de
        kp, ki = self.gains(e, de)
        b = self.ctx.belief
        v = ddq_d - kp * de - ki * e
        tau0 = np.einsum("...ij,...j->...i", b.mass_matrix(q), v) + b.bias(q, dq)      # (3.51)
        s = de + kp * (e - self.e0) + ki * self.int_e - self.de0                        # (3.53)
        tau1 = -self.gamma * self.switching(s)                                          # (3.55)
        self.int_e += e * self.dt_s
        sig = self.signals
        sig["s"][...] = s
        sig["tau_nominal"][...] = tau0
        sig["tau_switching"][...] = tau1
        sig["kp"][...] = kp
        sig["ki"][...] = ki
        return tau0 + tau1                                                              # (3.60)
