"""Fractional-order PID (PI^lambda D^mu, Podlubny 1999), with optional gravity compensation.

    tau = -Kp e - Ki D^(-lambda) e - Kd D^(mu) e  (+ g0(q))

with e = q - q_d.  The fractional operators are Gruenwald-Letnikov sums over a finite memory
(the short-memory principle): with h the tick and L = min(k, memory_s / h),

    D^a f(t_k) ~ h^(-a) sum_{j=0..L} c_j f(t_{k-j}),   c_0 = 1,  c_j = c_{j-1} (1 - (1 + a) / j).

a = -lambda is an integral of order lambda (lambda = 1: the rectangle rule including the current
sample), a = mu a derivative (mu = 1: the backward difference of e).  :func:`gl_weights` and
:func:`gl_apply` are the operators, tested against the closed form D^a t^p =
Gamma(p + 1) / Gamma(p + 1 - a) t^(p - a).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import param, per_joint
from .base import Controller


def gl_weights(order: float, n: int) -> np.ndarray:
    """Gruenwald-Letnikov coefficients c_0..c_{n-1} of D^order."""
    c = np.empty(n)
    c[0] = 1.0
    for j in range(1, n):
        c[j] = c[j - 1] * (1.0 - (1.0 + order) / j)
    return c


def gl_apply(samples: np.ndarray, h_s: float, order: float, memory: int | None = None) -> np.ndarray:
    """D^order of a sampled signal (first axis time, step ``h_s``) at every sample, GL sums."""
    x = np.asarray(samples, dtype=float)
    n = len(x)
    L = n if memory is None else min(n, memory + 1)
    c = gl_weights(order, L)
    out = np.zeros_like(x)
    for j in range(L):
        out[j:] += c[j] * x[: n - j]
    return out * h_s ** (-order)


@dataclass(frozen=True)
class FOPIDConfig:
    kp_nm_per_rad: tuple[float, ...] = param((400.0,), ge=0.0)
    ki_nm_per_rad_s: tuple[float, ...] = param((400.0,), ge=0.0, doc="gain of D^-lambda e, N m/(rad s^lambda)")
    kd_nm_s_per_rad: tuple[float, ...] = param((40.0,), ge=0.0, doc="gain of D^mu e, N m s^mu/rad")
    lambda_order: float = param(1.0, gt=0.0, le=2.0, doc="order of the integral")
    mu_order: float = param(1.0, gt=0.0, le=2.0, doc="order of the derivative")
    memory_s: float = param(1.0, gt=0.0, le=60.0, doc="Gruenwald-Letnikov memory, s")
    gravity_compensation: bool = True


class FOPID(Controller):
    name = "fopid"
    Config = FOPIDConfig
    SIGNALS = ("tau_nominal", "kp", "ki")
    SIGNAL_UNITS = {"tau_nominal": "N m", "kp": "N m/rad", "ki": "N m/(rad s^lambda)"}

    def __init__(self, config: FOPIDConfig, context):
        n = context.n_joints
        self.kp = per_joint(config.kp_nm_per_rad, n, "kp_nm_per_rad")
        self.ki = per_joint(config.ki_nm_per_rad_s, n, "ki_nm_per_rad_s")
        self.kd = per_joint(config.kd_nm_s_per_rad, n, "kd_nm_s_per_rad")
        self.memory = max(1, int(round(config.memory_s / context.dt_s)))
        h = float(context.dt_s)
        # rows: the integral's and the derivative's weights, scaled by h^-order, oldest sample's first
        weights = np.stack([gl_weights(-config.lambda_order, self.memory + 1) * h ** config.lambda_order,
                            gl_weights(config.mu_order, self.memory + 1) * h ** (-config.mu_order)])
        self._weights_oldest_first = np.ascontiguousarray(weights[:, ::-1])
        super().__init__(config, context)

    def _reset_state(self):
        # e history as a doubled ring of M = memory + 1 rows: tick k's e goes to rows k % M and
        # k % M + M, so the last L samples, oldest first, are always one contiguous slice
        self._hist = np.zeros((2 * (self.memory + 1), self.batch, self.n))

    def gains(self, e, de):
        """(Kp, Ki) for this tick: constant here (the fuzzy version schedules them)."""
        return self.kp, self.ki

    def _law(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        M = self.memory + 1
        p = self.ticks % M + M
        self._hist[p - M] = e
        self._hist[p] = e
        L = min(self.ticks, self.memory) + 1               # samples since t = 0, within the memory
        frac = np.tensordot(self._weights_oldest_first[:, M - L:], self._hist[p - L + 1:p + 1],
                            axes=(1, 0))                   # (2, B, n): sum_j c_j e(t_{k-j})
        integral, derivative = frac[0], frac[1]
        kp, ki = self.gains(e, de)
        tau = -kp * e - ki * integral - self.kd * derivative
        if self.config.gravity_compensation:
            tau = tau + self.ctx.belief.gravity(q)
        sig = self.signals
        sig["tau_nominal"][...] = tau
        sig["kp"][...] = kp
        sig["ki"][...] = ki
        return tau
