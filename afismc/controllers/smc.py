"""Classic sliding mode control (with a reaching phase), the thesis's point of departure.

    s = de + lambda e
    tau = M0(q) (ddq_d - lambda de) + N0(q, dq) - K sat(s / phi)     (or K sign(s))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..config import param, per_joint
from .base import Controller, sat


@dataclass(frozen=True)
class SMCConfig:
    lambda_per_s: tuple[float, ...] = param((20.0,), gt=0.0)
    gain_nm: tuple[float, ...] = param((20.0,), ge=0.0, doc="switching gain K")
    boundary_layer_rad_s: tuple[float, ...] = param((0.1,), gt=0.0, doc="phi, in units of s")
    switching: Literal["sat", "sign"] = "sat"


class SMC(Controller):
    name = "smc"
    Config = SMCConfig
    SIGNALS = ("s", "tau_nominal", "tau_switching")
    SIGNAL_UNITS = {"s": "rad/s", "tau_nominal": "N m", "tau_switching": "N m"}

    def __init__(self, config: SMCConfig, context):
        n = context.n_joints
        self.lam = per_joint(config.lambda_per_s, n, "lambda_per_s")
        self.gain = per_joint(config.gain_nm, n, "gain_nm")
        self.phi = per_joint(config.boundary_layer_rad_s, n, "boundary_layer_rad_s")
        super().__init__(config, context)

    def _law(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        s = de + self.lam * e
        b = self.ctx.belief
        tau0 = np.einsum("...ij,...j->...i", b.mass_matrix(q), ddq_d - self.lam * de) + b.bias(q, dq)
        u = np.sign(s) if self.config.switching == "sign" else sat(s / self.phi)
        tau1 = -self.gain * u
        self.signals["s"][...] = s
        self.signals["tau_nominal"][...] = tau0
        self.signals["tau_switching"][...] = tau1
        return tau0 + tau1
