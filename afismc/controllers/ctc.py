"""Computed-torque control with PD (the nominal part of ISMC, eq. 3.51, alone).

    tau = M0(q) (ddq_d - Kd de - Kp e) + N0(q, dq)

With a perfect model the error obeys  e'' + Kd e' + Kp e = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import param, per_joint
from .base import Controller


@dataclass(frozen=True)
class CTCConfig:
    kp_per_s2: tuple[float, ...] = param((400.0,), ge=0.0, doc="position gain (natural frequency^2)")
    kd_per_s: tuple[float, ...] = param((40.0,), ge=0.0, doc="velocity gain (2 zeta omega)")


class CTC(Controller):
    name = "ctc"
    Config = CTCConfig
    SIGNALS = ("tau_nominal",)
    SIGNAL_UNITS = {"tau_nominal": "N m"}

    def __init__(self, config: CTCConfig, context):
        self.kp = per_joint(config.kp_per_s2, context.n_joints, "kp_per_s2")
        self.kd = per_joint(config.kd_per_s, context.n_joints, "kd_per_s")
        super().__init__(config, context)

    def _law(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        b = self.ctx.belief
        v = ddq_d - self.kd * de - self.kp * e
        tau = np.einsum("...ij,...j->...i", b.mass_matrix(q), v) + b.bias(q, dq)
        self.signals["tau_nominal"][...] = tau
        return tau
