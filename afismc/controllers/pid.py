"""Independent-joint PID, with optional gravity compensation from the belief.

    tau = -Kp e - Ki int_0^t e dt - Kd de  (+ g0(q))

with e = q - q_d (so the gains are positive).  A baseline: it knows no dynamics beyond g0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import param, per_joint
from .base import Controller


@dataclass(frozen=True)
class PIDConfig:
    kp_nm_per_rad: tuple[float, ...] = param((400.0,), ge=0.0)
    ki_nm_per_rad_s: tuple[float, ...] = param((400.0,), ge=0.0)
    kd_nm_s_per_rad: tuple[float, ...] = param((40.0,), ge=0.0)
    gravity_compensation: bool = True


class PID(Controller):
    name = "pid"
    Config = PIDConfig
    SIGNALS = ("tau_nominal",)
    SIGNAL_UNITS = {"tau_nominal": "N m", "kp": "N m/rad", "ki": "N m/(rad s)"}

    def __init__(self, config: PIDConfig, context):
        n = context.n_joints
        self.kp = per_joint(config.kp_nm_per_rad, n, "kp_nm_per_rad")
        self.ki = per_joint(config.ki_nm_per_rad_s, n, "ki_nm_per_rad_s")
        self.kd = per_joint(config.kd_nm_s_per_rad, n, "kd_nm_s_per_rad")
        super().__init__(config, context)

    def _reset_state(self):
        self.int_e = np.zeros((self.batch, self.n))     # rad s

    def gains(self, e, de):
        """(Kp, Ki) for this tick: constant here (the fuzzy version schedules them)."""
        return self.kp, self.ki

    def _law(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        kp, ki = self.gains(e, de)
        tau = -kp * e - ki * self.int_e - self.kd * de
        if self.config.gravity_compensation:
            tau = tau + self.ctx.belief.gravity(q)
        self.int_e += e * self.dt_s
        sig = self.signals
        sig["tau_nominal"][...] = tau
        if "kp" in sig:
            sig["kp"][...] = kp
            sig["ki"][...] = ki
        return tau
