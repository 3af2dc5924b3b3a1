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
from typing import ClassVar, NamedTuple

import numpy as np

from afismc.config import param, per_joint
from afismc.controllers import fuzzy
from afismc.controllers.base import Controller
from afismc.controllers.schedule import GainSchedule, no_schedule, scheduled_gains
from afismc.jit import numba
from afismc.signals import KI, KP, TAU_NOMINAL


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
    """PI^lambda D^mu gains and orders, one value for every joint or one per joint."""
    kp_nm_per_rad: tuple[float, ...] = param((400.0,), ge=0.0, doc="proportional gain Kp, N m/rad")
    ki_nm_per_rad_s: tuple[float, ...] = param((400.0,), ge=0.0, doc="gain of D^-lambda e, N m/(rad s^lambda)")
    kd_nm_s_per_rad: tuple[float, ...] = param((40.0,), ge=0.0, doc="gain of D^mu e, N m s^mu/rad")
    lambda_order: float = param(1.0, gt=0.0, le=2.0, doc="order lambda of the integral, 1")
    mu_order: float = param(1.0, gt=0.0, le=2.0, doc="order mu of the derivative, 1")
    memory_s: float = param(1.0, gt=0.0, le=60.0, doc="Gruenwald-Letnikov memory, s")
    gravity_compensation: bool = param(True, doc="add the belief's gravity torque g0(q)")


class FOPIDParams(NamedTuple):
    kp: np.ndarray                 # N m/rad
    ki: np.ndarray                 # N m/(rad s^lambda)
    kd: np.ndarray                 # N m s^mu/rad
    gravity_compensation: bool
    schedule: GainSchedule
    weights_oldest_first: np.ndarray   # (2, M): the integral's and the derivative's GL weights x h^-order
    memory: int                    # M - 1 samples of history


class FOPIDState(NamedTuple):
    #: e history as a doubled ring of M = memory + 1 rows: tick k's e goes to rows k % M and
    #: k % M + M, so the last L samples, oldest first, are always one contiguous slice
    history: np.ndarray            # (2 M, B, n), rad


def fopid_params(config: FOPIDConfig, context, schedule: GainSchedule | None = None) -> FOPIDParams:
    n = context.n_joints
    h = float(context.dt_s)
    memory = max(1, int(round(config.memory_s / h)))
    weights = np.stack([gl_weights(-config.lambda_order, memory + 1) * h ** config.lambda_order,
                        gl_weights(config.mu_order, memory + 1) * h ** (-config.mu_order)])
    return FOPIDParams(kp=per_joint(config.kp_nm_per_rad, n, "kp_nm_per_rad"),
                       ki=per_joint(config.ki_nm_per_rad_s, n, "ki_nm_per_rad_s"),
                       kd=per_joint(config.kd_nm_s_per_rad, n, "kd_nm_s_per_rad"),
                       gravity_compensation=bool(config.gravity_compensation), schedule=schedule or no_schedule(n),
                       weights_oldest_first=np.ascontiguousarray(weights[:, ::-1]), memory=memory)


@numba.njit(cache=True, nogil=True)
def fopid_law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, p, st, out):
    """The PI^lambda D^mu law for rows r0..r1; out: tau, tau_nominal, kp, ki.

    The GL sums of all rows are one matrix product (weights (2, L) x history (L, rows x n)), as
    ``numpy.tensordot`` forms it in :meth:`FOPID.law_numpy`.
    """
    n = q.shape[1]
    M = p.memory + 1
    pos = k % M + M
    hist = st.history
    for r in range(r0, r1):
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            hist[pos - M, r, i] = e
            hist[pos, r, i] = e
    L = min(k, p.memory) + 1                                 # samples since t = 0, within the memory
    w = np.ascontiguousarray(p.weights_oldest_first[:, M - L:])
    h = np.ascontiguousarray(hist[pos - L + 1:pos + 1, r0:r1]).reshape((L, (r1 - r0) * n))
    frac = np.dot(w, h)                                      # (2, rows x n): sum_j c_j e(t_{k-j})
    scratch = fuzzy.scratch_arrays()
    for r in range(r0, r1):
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            de = dq[r, i] - dq_d[r, i]
            col = (r - r0) * n + i
            kp, ki = scheduled_gains(p.schedule, i, e, de, p.kp[i], p.ki[i], scratch)
            tau = -kp * e - ki * frac[0, col] - p.kd[i] * frac[1, col]
            if p.gravity_compensation:
                tau = tau + g0[r, i]
            out[0, r, i] = tau
            out[1, r, i] = tau
            out[2, r, i] = kp
            out[3, r, i] = ki


class FOPID(Controller):
    """Fractional-order PID (Gruenwald-Letnikov); signals tau_nominal (N m) and the gains in use."""
    name = "fopid"
    Config: ClassVar[type] = FOPIDConfig
    SIGNAL_UNITS = {TAU_NOMINAL: "N m", KP: "N m/rad", KI: "N m/(rad s^lambda)"}
    MODEL = "gravity"
    law = staticmethod(fopid_law)
    TUNABLE = {"kp_nm_per_rad": "gain", "ki_nm_per_rad_s": "gain", "kd_nm_s_per_rad": "gain",
               "lambda_order": "order", "mu_order": "order"}

    @staticmethod
    def params(config, context):
        return fopid_params(config, context)

    @staticmethod
    def initial_state(params, batch, n):
        return FOPIDState(np.zeros((2 * (params.memory + 1), batch, n)))

    def gains(self, e, de):
        """(Kp, Ki) for this tick: constant here (the fuzzy version schedules them)."""
        return self.params_tuple.kp, self.params_tuple.ki

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d):
        p = self.params_tuple
        e, de = q - q_d, dq - dq_d
        M = p.memory + 1
        pos = self.ticks % M + M
        hist = self.state.history
        hist[pos - M] = e
        hist[pos] = e
        L = min(self.ticks, p.memory) + 1
        frac = np.tensordot(p.weights_oldest_first[:, M - L:], hist[pos - L + 1:pos + 1], axes=(1, 0))
        integral, derivative = frac[0], frac[1]
        kp, ki = self.gains(e, de)
        tau = -kp * e - ki * integral - p.kd * derivative
        if p.gravity_compensation:
            tau = tau + self.ctx.belief.gravity(q)
        sig = self.signals
        sig[TAU_NOMINAL][...] = tau
        sig[KP][...] = kp
        sig[KI][...] = ki
        return self.tick_done(tau)
