"""What every controller is: a frozen config, a pure parameter function, a compiled law, its state.

Conventions (all controllers):

* error e = q - q_d and de = dq - dq_d (the thesis uses both signs; this one throughout);
* arrays carry a leading batch axis: q, dq, q_d, dq_d, ddq_d have shape (B, n) and the returned
  torque (B, n), in N m, already saturated to ``torque_limit_nm``;
* state (integrals, initial errors, histories) is advanced exactly once per call, one call per
  control tick of ``dt_s``; :meth:`Controller.reset` restores the state of a new run;
* after each call, :attr:`Controller.signals` holds that tick's internal signals, shape (B, n),
  named in :attr:`Controller.SIGNALS` with units in :attr:`Controller.SIGNAL_UNITS`; they are
  views of one array, :attr:`Controller.signal_block` (n_signals, B, n).

The law exists once, compiled (numba), as a function of rows r0..r1 of a batch::

    law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, params, state, out)

``k`` is the tick of the run (0 on the first), ``M0`` (B, n, n), ``N0`` (B, n) and ``g0`` (B, n)
the belief's M(q), N(q, dq) = c + g and g(q) at the measured state (filled when
:attr:`Controller.MODEL` asks for them), ``params`` the NamedTuple that the controller's pure
``params(config, context)`` returns, ``state`` a NamedTuple of (B, ...) arrays and ``out``
(1 + n_signals, B, n): ``out[0]`` the torque before saturation, ``out[1:]`` the signals.  The
compiled tick (:mod:`afismc.sim.kernel`) and :meth:`Controller.__call__` both call it;
:meth:`Controller.law_numpy` is the same law in numpy, term by term, the oracle the tests hold it to.

A controller is built from its frozen ``Config`` dataclass and a :class:`Context` (what the
controller may know: its model belief, the joint count, the tick and the actuator limits).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np

from afismc.jit import numba
from afismc.robots import Belief


@dataclass(frozen=True)
class Context:
    """What a controller is given besides its gains: its belief about the arm, the joint count,
    the control tick ``dt_s`` (s) and the motors' torque limits ``torque_limit_nm`` (N m, (n,))."""
    belief: Belief
    n_joints: int
    dt_s: float
    torque_limit_nm: np.ndarray


class CompiledLaw(NamedTuple):
    """Everything the compiled tick needs of a controller: the law, its parameters, its state,
    its output array and which belief terms it reads (``model``: "full", "gravity" or "none")."""
    law: Any
    params: tuple
    state: tuple
    out: np.ndarray
    model: str


#: how a tunable number is drawn (:mod:`afismc.studies.tuning`): "gain", "order" or (low, high, scale)
Tunable = Literal["gain", "order"] | tuple[float, float, Literal["log", "linear"]]


class Controller:
    """Base class: subclasses set ``name``, ``Config``, ``SIGNAL_UNITS``, ``MODEL``,
    the compiled ``law``, and implement ``params``, ``initial_state`` and ``law_numpy``."""

    name: ClassVar[str]
    Config: ClassVar[type]
    #: the law's signals, name -> unit, in the order the law writes them to ``out[1:]`` (the
    #: shared names are :data:`afismc.signals.CONTROLLER_SIGNALS`)
    SIGNAL_UNITS: ClassVar[dict[str, str]] = {}
    #: the signal names, in order: derived from SIGNAL_UNITS for every subclass (never written)
    SIGNALS: ClassVar[tuple[str, ...]] = ()
    #: which belief terms the law reads: M0 and N0 ("full"), g0 ("gravity") or none
    MODEL: ClassVar[Literal["full", "gravity", "none"]] = "none"
    #: the compiled law (see the module docstring)
    law: ClassVar[Any]
    #: what ``afismc tune`` searches, by config field: "gain" (log-uniform within start / spread ..
    #: start x spread, per joint when the start has a value per joint), "order" (uniform 0.5 .. 1.5)
    #: or (low, high, "log" | "linear"); declared by the law, never guessed from a name
    TUNABLE: ClassVar[dict[str, Tunable]] = {}
    #: what ``afismc tune`` searches besides, only when ``[tuning] search_also`` names it (same kinds
    #: as TUNABLE): numbers a tuning leaves alone unless asked, such as ISMC's boundary layer
    TUNABLE_ON_REQUEST: ClassVar[dict[str, Tunable]] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "SIGNALS" in cls.__dict__:
            raise TypeError(f"{cls.__name__}: declare SIGNAL_UNITS (name -> unit); SIGNALS is derived from it")
        cls.SIGNALS = tuple(cls.SIGNAL_UNITS)

    @classmethod
    def is_compiled(cls) -> bool:
        """Whether the law is a numba function the compiled tick can call (else: the Python tick)."""
        return hasattr(cls.law, "py_func")

    def __init__(self, config, context: Context):
        if not isinstance(config, self.Config):
            raise TypeError(f"{type(self).__name__} needs a {self.Config.__name__}, got {type(config).__name__}")
        #: the law's frozen Config (its class is the law's own: typed by it, not here)
        self.config: Any = config
        self.ctx = context
        self.n = context.n_joints
        self.dt_s = float(context.dt_s)
        self.torque_limit_nm = np.asarray(context.torque_limit_nm, dtype=float)
        if self.torque_limit_nm.shape != (self.n,):
            raise ValueError(f"torque_limit_nm must have shape ({self.n},)")
        #: the law's parameters, a pure function of (config, context)
        self.params_tuple: Any = self.params(config, context)
        self.reset(1)

    # -- what a subclass provides ------------------------------------------------------------
    @staticmethod
    def params(config, context: Context) -> tuple:
        """The law's parameters (a NamedTuple) from the config and the context; pure."""
        raise NotImplementedError

    @staticmethod
    def initial_state(params, batch: int, n: int) -> tuple:
        """The state of a new run of ``batch`` simulations (a NamedTuple of arrays)."""
        return ()

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d) -> np.ndarray:
        """The law in numpy, term by term (the oracle of :attr:`law`); advances the state."""
        raise NotImplementedError

    # -- the common part ------------------------------------------------------------------------
    def reset(self, batch: int = 1) -> None:
        """Start a new run of ``batch`` parallel simulations."""
        B, n = int(batch), self.n
        self.batch = B
        self.ticks = 0
        self.state = self.initial_state(self.params_tuple, B, n)
        self.out = np.zeros((1 + len(self.SIGNALS), B, n))
        self.signal_block = self.out[1:]
        self.signals: dict[str, np.ndarray] = dict(zip(self.SIGNALS, self.signal_block))
        self._M0 = np.zeros((B, n, n))          # kg m^2
        self._N0 = np.zeros((B, n))             # N m
        self._g0 = np.zeros((B, n))             # N m

    def compiled(self) -> CompiledLaw:
        """This controller's law, parameters and state for the compiled tick (batch of one)."""
        if self.batch != 1:
            raise ValueError(f"{self.name}: the compiled tick runs one simulation; reset(1) first")
        return CompiledLaw(type(self).law, self.params_tuple, self.state, self.out, self.MODEL)

    def __call__(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray,
                 ddq_d: np.ndarray) -> np.ndarray:
        """Torque (B, n) in N m for measured q (rad), dq (rad/s) and reference q_d, dq_d, ddq_d."""
        shape = (self.batch, self.n)
        arrays = [np.asarray(a, dtype=float) for a in (q, dq, q_d, dq_d, ddq_d)]
        for name, arr in zip(("q", "dq", "q_d", "dq_d", "ddq_d"), arrays):
            if arr.shape != shape:
                raise ValueError(f"{self.name}: {name} must have shape {shape}, got {arr.shape}")
        q, dq, q_d, dq_d, ddq_d = (np.ascontiguousarray(a) for a in arrays)
        b = self.ctx.belief
        if self.MODEL == "full":
            b.terms_into(q, dq, self._M0, self._N0)
        elif self.MODEL == "gravity":
            b.gravity_into(q, self._g0)
        type(self).law(0, self.batch, self.ticks, q, dq, q_d, dq_d, ddq_d, self._M0, self._N0, self._g0,
                       self.params_tuple, self.state, self.out)
        return self.tick_done(self.out[0])

    def tick_done(self, tau_nm: np.ndarray) -> np.ndarray:
        """End a tick: count it, and return the torque (B, n) saturated to the motors' limits (3.60)."""
        self.ticks += 1
        return saturate(tau_nm, self.torque_limit_nm)


def saturate(tau_nm: np.ndarray, limit_nm: np.ndarray) -> np.ndarray:
    """tau clipped to [-limit, limit] (a new array), as the compiled tick saturates."""
    out = np.minimum(tau_nm, limit_nm)
    return np.maximum(out, -limit_nm, out=out)


def sat(x: np.ndarray) -> np.ndarray:
    """The thesis's sat(): x clipped to [-1, 1] (§3.2.1, after eq. 3.60)."""
    return np.clip(x, -1.0, 1.0)


@numba.njit(cache=True, nogil=True, inline="always")
def mass_times(M0, r, i, v, n):
    """sum_j M0[r, i, j] v[j], summed in the order numpy's ``einsum`` uses on this machine's
    SIMD units (two interleaved lanes: even j, then odd j, then their sum), so that a compiled law
    equals its numpy form bit for bit."""
    even = 0.0
    odd = 0.0
    for j in range(0, n, 2):
        even += M0[r, i, j] * v[j]
    for j in range(1, n, 2):
        odd += M0[r, i, j] * v[j]
    return even + odd
