"""Independent-joint PID, with optional gravity compensation from the belief.

    tau = -Kp e - Ki int_0^t e dt - Kd de  (+ g0(q))

with e = q - q_d (so the gains are positive).  A baseline: it knows no dynamics beyond g0.
:mod:`afismc.controllers.fuzzy_pid` schedules Kp and Ki of the same law by FIS-2.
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


@dataclass(frozen=True)
class PIDConfig:
    """PID gains, one value for every joint or one per joint."""
    kp_nm_per_rad: tuple[float, ...] = param((400.0,), ge=0.0, doc="proportional gain Kp, N m/rad")
    ki_nm_per_rad_s: tuple[float, ...] = param((400.0,), ge=0.0, doc="integral gain Ki, N m/(rad s)")
    kd_nm_s_per_rad: tuple[float, ...] = param((40.0,), ge=0.0, doc="derivative gain Kd, N m s/rad")
    gravity_compensation: bool = param(True, doc="add the belief's gravity torque g0(q)")


class PIDParams(NamedTuple):
    kp: np.ndarray                 # N m/rad
    ki: np.ndarray                 # N m/(rad s)
    kd: np.ndarray                 # N m s/rad
    dt_s: float
    gravity_compensation: bool
    schedule: GainSchedule
    n_signals: int                 # 1 (tau_nominal) or 3 (with the scheduled kp, ki)


class PIDState(NamedTuple):
    int_e: np.ndarray              # int_0^t e dt, rad s, (B, n)


def pid_params(config: PIDConfig, context, schedule: GainSchedule | None = None, n_signals: int = 1) -> PIDParams:
    n = context.n_joints
    return PIDParams(kp=per_joint(config.kp_nm_per_rad, n, "kp_nm_per_rad"),
                     ki=per_joint(config.ki_nm_per_rad_s, n, "ki_nm_per_rad_s"),
                     kd=per_joint(config.kd_nm_s_per_rad, n, "kd_nm_s_per_rad"), dt_s=float(context.dt_s),
                     gravity_compensation=bool(config.gravity_compensation), schedule=schedule or no_schedule(n),
                     n_signals=n_signals)


@numba.njit(cache=True, nogil=True)
def pid_law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, p, st, out):
    """tau = -Kp e - Ki int e dt - Kd de (+ g0) for rows r0..r1; out: tau, tau_nominal (, kp, ki)."""
    n = q.shape[1]
    scratch = fuzzy.scratch_arrays()
    for r in range(r0, r1):
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            de = dq[r, i] - dq_d[r, i]
            kp, ki = scheduled_gains(p.schedule, i, e, de, p.kp[i], p.ki[i], scratch)
            tau = -kp * e - ki * st.int_e[r, i] - p.kd[i] * de
            if p.gravity_compensation:
                tau = tau + g0[r, i]
            st.int_e[r, i] += e * p.dt_s
            out[0, r, i] = tau
            out[1, r, i] = tau
            if p.n_signals == 3:
                out[2, r, i] = kp
                out[3, r, i] = ki


class PID(Controller):
    """Independent-joint PID with gravity compensation (a baseline); signal tau_nominal (N m)."""
    name = "pid"
    Config: ClassVar[type] = PIDConfig
    SIGNAL_UNITS = {TAU_NOMINAL: "N m"}
    MODEL = "gravity"
    law = staticmethod(pid_law)
    TUNABLE = {"kp_nm_per_rad": "gain", "ki_nm_per_rad_s": "gain", "kd_nm_s_per_rad": "gain"}

    @staticmethod
    def params(config, context):
        return pid_params(config, context)

    @staticmethod
    def initial_state(params, batch, n):
        return PIDState(np.zeros((batch, n)))

    def gains(self, e, de):
        """(Kp, Ki) for this tick: constant here (the fuzzy version schedules them)."""
        return self.params_tuple.kp, self.params_tuple.ki

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d):
        p = self.params_tuple
        e, de = q - q_d, dq - dq_d
        kp, ki = self.gains(e, de)
        tau = -kp * e - ki * self.state.int_e - p.kd * de
        if p.gravity_compensation:
            tau = tau + self.ctx.belief.gravity(q)
        self.state.int_e[...] += e * self.dt_s
        sig = self.signals
        sig[TAU_NOMINAL][...] = tau
        if KP in sig:
            sig[KP][...] = kp
            sig[KI][...] = ki
        return self.tick_done(tau)
