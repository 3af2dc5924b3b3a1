"""The loop's unmodeled dynamics: transport delay, motor slew limit and lag, encoder quantization and
velocity estimation (what makes sliding modes chatter on a real arm).

Defaults keep the ideal loop (measure, compute and apply in the same tick, an ideal torque source,
q and dq measured exactly), bit for bit.  Per control tick k (period dt, ``S`` physics steps of
``h`` each):

* **sensor** (:class:`SensorConfig`): the angle the controller sees is the encoder's,
  ``q_m = r * round((q + n_q) / r)`` with ``r = 2 pi / counts_per_rev`` (no quantization when
  ``counts_per_rev = 0``); its velocity is ``dq + n_dq`` (``"exact"``), the backward difference
  ``v_k = (q_m,k - q_m,k-1) / dt`` with ``v_0 = 0`` (``"difference"``), or that difference through a
  first-order low-pass, ``w_k = w_k-1 + a (v_k - w_k-1)``, ``a = 1 - exp(-2 pi f_c dt)``, ``w_-1 = 0``
  (``"filtered"``).
* **actuator** (:class:`ActuatorConfig`): the command of tick k (saturated, times the motors'
  input gain) is issued at t_k and reaches the motor ``D = delay_s / h`` physics steps later:
  during physics step j of tick k the motor's input is the command of tick
  ``floor((k S + j - D) / S)``, zero before the first; that input passes a slew limit (at most
  ``rate_limit_nm_per_s * h`` per physics step) and a first-order lag with time constant T,
  integrated exactly for an input held over each physics step, ``y_j = y_j-1 + b (u_j - y_j-1)``,
  ``b = 1 - exp(-h / T)`` (MuJoCo's ``dyntype="filterexact"``), the motor starting at rest (y = 0).
  The torque ``y_j`` acts over physics step j; a tick's recorded ``tau_applied_nm`` is the torque
  of its first physics step.

The controller is told none of it (its model is the ideal loop) unless its own config says so.
An arm's own MJCF motors with ``dyntype="filter"`` or ``"filterexact"`` are accepted: their lag is
MuJoCo's, on top of (or instead of) ``time_constant_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from afismc.config import param
from afismc.errors import ConfigError

VELOCITY_MODES = {"exact": 0, "difference": 1, "filtered": 2}


@dataclass(frozen=True)
class ActuatorConfig:
    """Between the command and the joint: transport delay, slew limit and first-order motor lag."""
    delay_s: float = param(0.0, ge=0.0, le=1.0, doc="transport delay from measurement to applied torque, s (a "
                                                    "multiple of the physics step)")
    time_constant_s: float = param(0.0, ge=0.0, le=10.0, doc="first-order motor lag, s (0: none), integrated "
                                                             "exactly per physics step as MuJoCo's filterexact")
    rate_limit_nm_per_s: float | None = param(None, gt=0.0, doc="torque slew limit, N m/s; None: none")


@dataclass(frozen=True)
class SensorConfig:
    """What the controller measures: an encoder's quantized angle and an estimated velocity."""
    counts_per_rev: int = param(0, ge=0, le=2**40, doc="encoder counts per revolution of q (0: q exact)")
    velocity: Literal["exact", "difference", "filtered"] = param(
        "exact", doc="exact: dq measured; difference: backward difference of the quantized q; filtered: that "
                     "difference through a first-order low-pass at velocity_cutoff_hz")
    velocity_cutoff_hz: float = param(200.0, gt=0.0, le=1e6, doc="the filtered estimator's cutoff, Hz")


class LoopParams(NamedTuple):
    """The numbers the tick reads (one per case)."""
    q_resolution_rad: float        # encoder step, rad (0: none)
    velocity_mode: int             # VELOCITY_MODES
    velocity_alpha: float          # a of the filtered estimator
    delay_steps: int               # D, physics steps
    rate_step_nm: float            # slew limit per physics step, N m (inf: none)
    lag_beta: float                # b of the lag (0: none)
    plain: bool                    # no delay, no slew limit, no lag: the command acts at once


class LoopState(NamedTuple):
    """The loop's memory between ticks (and between a run's blocks of ticks)."""
    q_prev: np.ndarray             # (n,) the last tick's measured q, rad
    v_filt: np.ndarray             # (n,) the filtered velocity, rad/s
    ring: np.ndarray               # (R, n) the commands of the last R ticks, N m
    motor: np.ndarray              # (n,) the motor's output, N m
    work: np.ndarray               # (n,) the motor's input this physics step, N m


def loop_params(actuator: ActuatorConfig, sensor: SensorConfig, timestep_s: float, control_period_s: float,
                where: str = "case") -> LoopParams:
    """The tick's numbers for a plant of physics step ``timestep_s`` (s) and control period
    ``control_period_s`` (s); a delay that is not a whole number of physics steps is refused."""
    steps = actuator.delay_s / timestep_s
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ConfigError(f"{where}: actuator.delay_s = {actuator.delay_s!r} is {steps:.6g} physics steps of "
                          f"{timestep_s!r} s; allowed: a whole number of physics steps")
    dt = control_period_s
    alpha = 1.0 - math.exp(-2.0 * math.pi * sensor.velocity_cutoff_hz * dt)
    beta = 1.0 - math.exp(-timestep_s / actuator.time_constant_s) if actuator.time_constant_s > 0 else 0.0
    rate = math.inf if actuator.rate_limit_nm_per_s is None else actuator.rate_limit_nm_per_s * timestep_s
    delay = int(round(steps))
    res = 2.0 * math.pi / sensor.counts_per_rev if sensor.counts_per_rev else 0.0
    return LoopParams(res, VELOCITY_MODES[sensor.velocity], alpha, delay, rate, beta,
                      delay == 0 and rate == math.inf and beta == 0.0)


def loop_state(params: LoopParams, n_joints: int, substeps: int) -> LoopState:
    """A run's loop memory at t = 0 (the motors at rest, no command issued yet)."""
    ring = -(-params.delay_steps // substeps) + 1              # ticks a command waits, plus the newest
    return LoopState(np.zeros(n_joints), np.zeros(n_joints), np.zeros((ring, n_joints)), np.zeros(n_joints),
                     np.zeros(n_joints))


def motor_output(lp: LoopParams, ls: LoopState, step: int, substeps: int) -> np.ndarray:
    """:func:`afismc.sim.kernel.actuate_step` in numpy (the Python tick's, its oracle): the motors'
    output over physics step ``step``, N m, also written to ``ls.motor``."""
    m = (step - lp.delay_steps) // substeps
    u = ls.ring[m % ls.ring.shape[0]].copy() if m >= 0 else np.zeros_like(ls.motor)
    if lp.rate_step_nm < np.inf:
        lo, hi = ls.work - lp.rate_step_nm, ls.work + lp.rate_step_nm
        u = np.where(u < lo, lo, np.where(u > hi, hi, u))
    ls.work[:] = u
    ls.motor[:] = ls.motor + lp.lag_beta * (u - ls.motor) if lp.lag_beta > 0.0 else u
    return ls.motor.copy()
