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

The law runs compiled (:func:`ismc_law`, one call per tick for the whole batch, AFISMC's fuzzy
blocks included); :meth:`ISMC.law_numpy` is the same law in numpy, term by term, kept as the
oracle the compiled one is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from .. import fuzzy
from ..config import param, per_joint
from .base import Controller, sat


#: switching functions of the compiled law
SWITCH_SAT, SWITCH_SIGN, SWITCH_FUZZY = 0, 1, 2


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
    SIGNAL_UNITS = {"s": "rad/s", "tau_nominal": "N m", "tau_switching": "N m", "kp": "1/s", "ki": "1/s^2"}

    def __init__(self, config, context):
        n = context.n_joints
        self.kp0 = per_joint(config.kp_per_s, n, "kp_per_s")
        self.ki0 = per_joint(config.ki_per_s2, n, "ki_per_s2")
        self.gamma = per_joint(config.gamma_nm, n, "gamma_nm")
        self.phi = per_joint(config.phi_rad_s, n, "phi_rad_s")
        super().__init__(config, context)
        self._setup_kernel(**self._kernel_args())

    def _kernel_args(self) -> dict:
        """What the compiled law needs beyond the ISMC gains (AFISMC adds its fuzzy blocks)."""
        return {}

    def _setup_kernel(self, fis2=None, fis1=None, e_gain=None, de_gain=None, spreads=(0.0, 0.0),
                      universe=(-1.0, 1.0), f1_max=1.0):
        """Pack the compiled law's parameters.  ISMC: constant gains, sat or sign; with ``fis2``
        the gains are scheduled, with ``fis1`` it switches by FIS-1 (AFISMC passes them).

        ``_par`` (6, n): Kp0, Ki0, Gamma, s gain (1/phi, or U_hi/phi for FIS-1), e and de gains of
        FIS-2; ``_cfg``: dt, spread_kp, spread_ki, universe lo and hi, F1(U_hi), first tick,
        fuzzy gains, switching mode.
        """
        n = self.n
        if fis1 is not None:
            switch_mode, s_gain = SWITCH_FUZZY, universe[1] / self.phi
        else:
            switch_mode = SWITCH_SIGN if self.config.switching == "sign" else SWITCH_SAT
            s_gain = 1.0 / self.phi
        ones = np.ones(n)
        self._par = np.stack([self.kp0, self.ki0, self.gamma, s_gain,
                              ones if e_gain is None else np.asarray(e_gain, dtype=float),
                              ones if de_gain is None else np.asarray(de_gain, dtype=float)])
        self._cfg = np.array([self.dt_s, spreads[0], spreads[1], universe[0], universe[1], f1_max,
                              1.0, float(fis2 is not None), float(switch_mode)])
        self._f2 = (fis2 or _PLACEHOLDER_FIS2).tables
        self._f1 = (fis1 or _PLACEHOLDER_FIS1).tables

    def _reset_state(self):
        B, n = self.batch, self.n
        self._state = np.zeros((3, B, n))
        self.int_e, self.e0, self.de0 = self._state   # int_0^t e dt (rad s), e(0) (rad), de(0) (rad/s)
        self._M0 = np.empty((B, n, n))                 # M0(q), kg m^2
        self._N0 = np.empty((B, n))                    # N0(q, dq), N m
        self._out = np.zeros((1 + len(self.SIGNALS), B, n))
        self._tau = self._out[0]                       # N m
        self.signal_block = self._out[1:]

    # hooks of the numpy oracle (AFISMC replaces them) ---------------------------------------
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
        self.ctx.belief.terms_into(q, dq, self._M0, self._N0)
        self._cfg[6] = self.ticks == 0
        if self.parallel and self.batch >= _PARALLEL_MIN_BATCH:
            ismc_law_parallel(q, dq, q_d, dq_d, ddq_d, self._M0, self._N0, self._par, self._cfg,
                              self._state, self._out, *self._f2, *self._f1, numba.get_num_threads())
        else:
            ismc_law(q, dq, q_d, dq_d, ddq_d, self._M0, self._N0, self._par, self._cfg, self._state,
                     self._out, *self._f2, *self._f1)
        return self._tau

    def compiled_law(self):
        """(kernel, arrays) for a compiled loop: ``kernel(r0, r1, q, dq, q_d, dq_d, ddq_d, M0, N0,
        *arrays)`` advances rows r0..r1 by one tick (``arrays[1][6]`` is the first-tick flag; the
        torque is ``arrays[3][0]`` and the signals ``arrays[3][1:]``)."""
        return _ismc_rows, (self._par, self._cfg, self._state, self._out, *self._f2, *self._f1)

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d):
        """The same law in numpy, term by term (the oracle of :func:`ismc_law`); advances the state."""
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
        self.ticks += 1
        return np.clip(tau0 + tau1, -self.torque_limit_nm, self.torque_limit_nm)            # (3.60)


_PLACEHOLDER_FIS2 = fuzzy.fis2()      # tables of the right types for a law that does not use them
_PLACEHOLDER_FIS1 = fuzzy.fis1()


_PARALLEL_MIN_BATCH = 64     # simulations from which the law runs on all cores


@numba.njit(cache=True, nogil=True)
def ismc_law(q, dq, q_d, dq_d, ddq_d, M0, N0, par, cfg, state, out, f2f, f2i, f1f, f1i):
    """Eqs. 3.51-3.60 for a batch (B, n), compiled (see :func:`_ismc_rows`)."""
    _ismc_rows(0, q.shape[0], q, dq, q_d, dq_d, ddq_d, M0, N0, par, cfg, state, out, f2f, f2i, f1f, f1i)


@numba.njit(cache=True, parallel=True)
def ismc_law_parallel(q, dq, q_d, dq_d, ddq_d, M0, N0, par, cfg, state, out, f2f, f2i, f1f, f1i,
                      n_chunks):
    """:func:`ismc_law` with the rows split over the cores (each row's arithmetic unchanged)."""
    B = q.shape[0]
    size = (B + n_chunks - 1) // n_chunks
    for c in numba.prange(n_chunks):
        _ismc_rows(c * size, min(B, (c + 1) * size), q, dq, q_d, dq_d, ddq_d, M0, N0, par, cfg,
                   state, out, f2f, f2i, f1f, f1i)


@numba.njit(cache=True, nogil=True)
def _ismc_rows(r0, r1, q, dq, q_d, dq_d, ddq_d, M0, N0, par, cfg, state, out, f2f, f2i, f1f, f1i):
    """Eqs. 3.51-3.60 for rows r0..r1 of a batch (B, n), with AFISMC's FIS-2 gains and FIS-1 switching.

    ``par``, ``cfg`` as packed by :meth:`ISMC._setup_kernel`; ``state`` (3, B, n) holds int e dt,
    e(0), de(0); ``out`` (6, B, n) receives tau, s, tau_nominal, tau_switching, Kp, Ki.  Gains are
    Kp0, Ki0, or with fuzzy gains Kp0 (1 - spread + 2 spread y), y the FIS-2 output normalised to
    [0, 1] on the universe; the switching function is sat(s/phi), sign(s) or FIS-1 / F1(U_hi).
    """
    n = q.shape[1]
    kp0, ki0, gamma, s_gain, e_gain, de_gain = par[0], par[1], par[2], par[3], par[4], par[5]
    dt, spread_kp, spread_ki, lo, hi, f1_max = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5]
    first, fuzzy_gains, switch_mode = cfg[6] != 0.0, cfg[7] != 0.0, int(cfg[8])
    int_e, e0, de0 = state[0], state[1], state[2]
    tau, s_out, tau0_out, tau1_out, kp_out, ki_out = out[0], out[1], out[2], out[3], out[4], out[5]
    mu0, mu1, cut, pts, fout = fuzzy.scratch_arrays()
    for r in range(r0, r1):
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            de = dq[r, i] - dq_d[r, i]
            if first:
                e0[r, i] = e
                de0[r, i] = de
            kp, ki = kp0[i], ki0[i]
            if fuzzy_gains:                                      # FIS-2, Tables 3.4 / 3.5
                fuzzy.eval_one(e * e_gain[i], de * de_gain[i], f2f, f2i, mu0, mu1, cut, pts, fout, 0)
                kp = kp * (1.0 - spread_kp + 2.0 * spread_kp * (fout[0, 0] - lo) / (hi - lo))
                ki = ki * (1.0 - spread_ki + 2.0 * spread_ki * (fout[0, 1] - lo) / (hi - lo))
            kp_out[r, i] = kp
            ki_out[r, i] = ki
            tau1_out[r, i] = ddq_d[r, i] - kp * de - ki * e     # v, kept here until tau0 is done
            s_out[r, i] = de + kp * (e - e0[r, i]) + ki * int_e[r, i] - de0[r, i]      # (3.53)
            int_e[r, i] += e * dt
        for i in range(n):
            t0 = N0[r, i]
            for j in range(n):
                t0 += M0[r, i, j] * tau1_out[r, j]
            tau0_out[r, i] = t0                                                          # (3.51)
        for i in range(n):
            x = s_out[r, i] * s_gain[i]
            if switch_mode == 0:                                 # sat(s / phi)
                u = min(1.0, max(-1.0, x))
            elif switch_mode == 1:                               # sign(s)
                u = 0.0 if s_out[r, i] == 0.0 else (1.0 if s_out[r, i] > 0.0 else -1.0)
            else:                                                # FIS-1, Table 3.3
                fuzzy.eval_one(x, x, f1f, f1i, mu0, mu1, cut, pts, fout, 0)
                u = fout[0, 0] / f1_max
            tau1_out[r, i] = -gamma[i] * u                                               # (3.55)
            tau[r, i] = tau0_out[r, i] + tau1_out[r, i]                                  # (3.60)
