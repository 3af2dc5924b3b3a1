"""What every controller is: a small object with a fixed call signature and its own state.

Conventions (all controllers):

* error e = q - q_d and de = dq - dq_d (the thesis uses both signs; this one throughout);
* arrays carry a leading batch axis: q, dq, q_d, dq_d, ddq_d have shape (B, n) and the returned
  torque (B, n), in N m, already saturated to ``torque_limit_nm``;
* state (integrals, initial errors, scheduled gains) is advanced exactly once per call, one call
  per control tick of ``dt_s``; :meth:`Controller.reset` restores the state of a new run;
* after each call, :attr:`Controller.signals` holds that tick's internal signals, shape (B, n),
  named in :attr:`Controller.SIGNALS`; they are views of one array,
  :attr:`Controller.signal_block` (n_signals, B, n), which a recorder copies in one go.

A controller is built from its frozen ``Config`` dataclass and a :class:`Context` (what the
controller may know: its model belief, the joint count, the tick and the actuator limits).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..beliefs import Belief


@dataclass(frozen=True)
class Context:
    """What a controller is given besides its gains."""
    belief: Belief
    n_joints: int
    dt_s: float
    torque_limit_nm: np.ndarray


class Controller:
    """Base class: subclasses set ``name``, ``Config``, ``SIGNALS`` and implement ``_law``."""

    name: ClassVar[str]
    Config: ClassVar[type]
    SIGNALS: ClassVar[tuple[str, ...]] = ()
    #: unit of each signal
    SIGNAL_UNITS: ClassVar[dict[str, str]] = {}
    #: whether a large batch may use every core (off when the caller runs batches in threads)
    parallel: bool = True

    def __init__(self, config, context: Context):
        if not isinstance(config, self.Config):
            raise TypeError(f"{type(self).__name__} needs a {self.Config.__name__}, got {type(config).__name__}")
        self.config = config
        self.ctx = context
        self.n = context.n_joints
        self.dt_s = float(context.dt_s)
        self.torque_limit_nm = np.asarray(context.torque_limit_nm, dtype=float)
        if self.torque_limit_nm.shape != (self.n,):
            raise ValueError(f"torque_limit_nm must have shape ({self.n},)")
        self._neg_limit = -self.torque_limit_nm
        self.batch = 0
        self.signals: dict[str, np.ndarray] = {}
        self.reset(1)

    def reset(self, batch: int = 1) -> None:
        """Start a new run of ``batch`` parallel simulations."""
        self.batch = int(batch)
        self.ticks = 0
        self.signal_block = np.zeros((len(self.SIGNALS), self.batch, self.n))
        self._reset_state()
        self.signals = dict(zip(self.SIGNALS, self.signal_block))

    def _reset_state(self) -> None:
        pass

    def __call__(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray,
                 ddq_d: np.ndarray) -> np.ndarray:
        """Torque (B, n) in N m for measured q (rad), dq (rad/s) and reference q_d, dq_d, ddq_d."""
        shape = (self.batch, self.n)
        if not (q.shape == dq.shape == q_d.shape == dq_d.shape == ddq_d.shape == shape):
            for name, arr in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d), ("ddq_d", ddq_d)):
                if arr.shape != shape:
                    raise ValueError(f"{self.name}: {name} must have shape {shape}, got {arr.shape}")
        tau = self._law(q, dq, q_d, dq_d, ddq_d)
        self.ticks += 1
        out = np.empty_like(tau)
        np.minimum(tau, self.torque_limit_nm, out=out)
        return np.maximum(out, self._neg_limit, out=out)

    def _law(self, q, dq, q_d, dq_d, ddq_d) -> np.ndarray:
        raise NotImplementedError


def sat(x: np.ndarray) -> np.ndarray:
    """The thesis's sat(): x clipped to [-1, 1] (§3.2.1, after eq. 3.60)."""
    return np.clip(x, -1.0, 1.0)
