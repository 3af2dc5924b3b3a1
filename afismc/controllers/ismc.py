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

The law is :func:`ismc_law` (compiled; AFISMC's fuzzy blocks included, see
:mod:`afismc.controllers.afismc`), its parameters :class:`ISMCParams` from the pure
:func:`ismc_params`; :meth:`ISMC.law_numpy` is the same law in numpy, term by term, the oracle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from afismc.config import param, per_joint
from afismc.controllers import fuzzy, phi_rule
from afismc.controllers.base import Controller, sat
from afismc.controllers.schedule import UNUSED_FIS2, scheduled_gain
from afismc.jit import numba
from afismc.signals import KI, KP, PHI, TAU_NOMINAL, TAU_SWITCHING, S

#: switching functions of the compiled law
SWITCH_SAT, SWITCH_SIGN, SWITCH_FUZZY, SWITCH_FUZZY_PIECES = 0, 1, 2, 3


@dataclass(frozen=True)
class ISMCConfig:
    """Gains of ISMC (eqs. 3.51-3.59), one value for every joint or one per joint."""
    kp_per_s: tuple[float, ...] = param((40.0,), gt=0.0, doc="Kp of eqs. 3.51/3.53 (multiplies de), 1/s")
    ki_per_s2: tuple[float, ...] = param((400.0,), gt=0.0, doc="Ki of eqs. 3.51/3.53 (multiplies e), 1/s^2")
    gamma_nm: tuple[float, ...] = param((20.0,), ge=0.0, doc="switching gain Gamma of eq. 3.55, N m")
    phi_rad_s: tuple[float, ...] = param((0.25,), ge=1e-6, doc="boundary layer phi of sat(s/phi), rad/s (units of s)")
    switching: Literal["sat", "sign"] = param("sat", doc="sat(s/phi) (eq. 3.59) or sign(s) (eq. 3.55)")
    sliding_surface: Literal["integrated", "eq3.53"] = param(
        "integrated", doc="integrated: s = de - de(0) + z with dz/dt = Kp de + Ki e at each tick's gains (the "
                      "integral term of eq. 3.52); eq3.53: the closed form, exact for constant gains only")
    phi_rule: Literal["discrete_stability", "per_joint", "fixed"] = param(
        "discrete_stability", doc="discrete_stability: phi raised each tick to dt ||M0^-1|| Gamma u'(0) / "
                                  "loop_gain_max where that exceeds phi_rad_s (every joint alike); per_joint: "
                                  "each joint's phi by its own row of M0^-1 where that raises the layers less "
                                  "(afismc.controllers.phi_rule); fixed: phi_rad_s")
    loop_gain_max: float = param(1.0, gt=0.0, lt=2.0, doc="the switching loop's largest discrete loop product "
                                 "the phi rule allows without delay, 1 (the loop is stable below 2)")
    believed_delay_s: float = param(0.0, ge=0.0, le=1.0, doc="the loop delay the phi rule allows for, s (rounded "
                                    "to control ticks d): the allowed product shrinks by sin(pi / (2 (2d + 1))), "
                                    "keeping it below the delayed loop's limit 2 sin(pi / (2 (2d + 1)))")


class ISMCParams(NamedTuple):
    """The compiled law's parameters (see :func:`ismc_params`); per-joint arrays are (n,)."""
    kp0_per_s: np.ndarray          # base Kp
    ki0_per_s2: np.ndarray         # base Ki
    gamma_nm: np.ndarray           # Gamma
    s_gain: np.ndarray             # 1/phi (sat), or U_hi/phi (FIS-1's input scale), s/rad
    e_gain: np.ndarray             # FIS-2's input scale of e, U_hi / e_scale, 1/rad
    de_gain: np.ndarray            # FIS-2's input scale of de, U_hi / de_scale, s/rad
    dt_s: float
    spread_kp: float               # Kp varies within Kp0 (1 +/- spread_kp)
    spread_ki: float
    universe_lo: float             # FIS-2's output universe
    universe_hi: float
    f1_max: float                  # FIS-1's output at the universe edge (normalises it to 1)
    fuzzy_gains: bool              # schedule Kp, Ki by FIS-2
    fis2_swapped: bool             # Table 3.4 schedules Ki (the gain on e) and Table 3.5 Kp (eq. 3.51's names)
    switch_mode: int               # SWITCH_SAT, SWITCH_SIGN, SWITCH_FUZZY (FIS-1's kernel) or SWITCH_FUZZY_PIECES
    #                                (FIS-1's piecewise form, fuzzy.piecewise_table)
    fis2_sign: float               # FIS-2 reads (sign e, sign de): +1 e = q - q_d, -1 e = q_d - q (the thesis's)
    integrated: bool               # s from the integrated surface (eq. 3.52) rather than eq. 3.53
    phi_rule: int                  # phi_rule.RULE_OFF, RULE_UNIFORM or RULE_PER_JOINT
    loop_gain_max: float
    switch_slope: float            # du/d(s/phi) at s = 0: 1 (sat), ~1.70 (FIS-1), 0 (sign: no phi)
    phi0_rad_s: np.ndarray         # the configured phi
    phi_rule_bound: float          # the largest ||M0^-1|| (kg^-1 m^-2) at which the rule raises no phi
    gain_filtered: bool            # the scheduled gains pass a first-order filter
    gain_alpha: np.ndarray         # its discrete factor dt / (tau + dt) per joint
    fis2_floats: np.ndarray        # FIS-2's tables (FuzzySystem.tables)
    fis2_ints: np.ndarray
    fis2_pieces: np.ndarray        # FIS-2's piecewise form (fuzzy.piecewise_table2, or fuzzy.NO_PIECES2)
    fis1_floats: np.ndarray        # FIS-1's tables
    fis1_ints: np.ndarray
    fis1_pieces: np.ndarray        # FIS-1's piecewise form (fuzzy.piecewise_table; unused unless SWITCH_FUZZY_PIECES)


class ISMCState(NamedTuple):
    """int_0^t e dt (rad s), e(0) (rad), de(0) (rad/s), the integrated surface's z (rad/s), the
    last tick's e (rad) and the filtered gains (1/s, 1/s^2); each (B, n).  ``fis_scratch``: the
    fuzzy kernel's work arrays (:func:`afismc.controllers.fuzzy.scratch_arrays`), allocated with
    the state so that the law allocates nothing per tick; they carry nothing from tick to tick."""
    int_e: np.ndarray
    e0: np.ndarray
    de0: np.ndarray
    z: np.ndarray
    e_prev: np.ndarray
    kp_f: np.ndarray
    ki_f: np.ndarray
    fis_scratch: tuple
    #: (n + B + 1, n) the phi rule's rows: M0^T M0 (rows 0..n-1, work), each batch row's
    #: eigenvector of it at its smallest eigenvalue (rows n..n+B-1: the next tick's start of
    #: :func:`afismc.controllers.phi_rule.smallest_eigenvalue_certified`, carried from tick to tick)
    #: and a work vector (the last row); one array, not three: each field more of this state costs
    #: the compiled tick about 1 us on the UR5e (measured)
    phi_work: np.ndarray
    #: (2, n, n) the Cholesky factors' work matrices: the factor and its certificate's (carry nothing)
    chol: np.ndarray
    #: (2, n) the two rules' phi this tick and (n, 2n) the inverse's work matrix (the per-joint rule)
    need: np.ndarray
    work: np.ndarray


_UNUSED_FIS1 = fuzzy.fis1()
#: FIS-1's pieces where the law has none: read-only, as a table's are (fuzzy.piecewise_table), so that
#: ISMC's parameters have AFISMC's numba types and the two laws share one compiled tick per belief
#: (a writable placeholder made ISMC compile the tick a second time: 15 s a belief, cold)
_NO_PIECES = np.zeros((2, 7))
_NO_PIECES.setflags(write=False)


def ismc_params(config: ISMCConfig, context, fis1: fuzzy.FuzzySystem | None = None,
                fis2: fuzzy.FuzzySystem | None = None, e_scale_rad=None, de_scale_rad_s=None,
                spreads: tuple[float, float] = (0.0, 0.0), fis2_sign: float = 1.0,
                gain_time_constant_s: np.ndarray | None = None, fis2_swapped: bool = False) -> ISMCParams:
    """The law's parameters from ISMC's gains; with ``fis2`` (and its input scales and spreads)
    the gains are scheduled, with ``fis1`` the switching function is FIS-1 (AFISMC passes them).

    The universes are the fuzzy systems' own: FIS-1's input edge U_hi puts |s| = phi at the edge,
    FIS-2's output universe normalises the scheduled gains.
    """
    n = context.n_joints
    phi = per_joint(config.phi_rad_s, n, "phi_rad_s")
    pieces = fis1.pieces if fis1 is not None else None
    if fis1 is not None:
        edge = fis1.input_universes[0].hi
        switch_mode, s_gain = (SWITCH_FUZZY if pieces is None else SWITCH_FUZZY_PIECES), edge / phi
        f1_max = float(fis1(np.array(edge))[0])
        h = 1e-6 * edge            # (the slope by the kernel: a difference quotient magnifies any rounding)
        slope = float((fis1.exact(np.array(h))[0] - fis1.exact(np.array(-h))[0]) / (2 * h)) * edge / f1_max
    else:
        switch_mode = SWITCH_SIGN if config.switching == "sign" else SWITCH_SAT
        s_gain, f1_max = 1.0 / phi, 1.0
        slope = 0.0 if switch_mode == SWITCH_SIGN else 1.0
    ones = np.ones(n)
    if fis2 is not None:
        edge2 = fis2.input_universes[0].hi
        e_gain = edge2 / per_joint(e_scale_rad, n, "e_scale_rad")
        de_gain = fis2.input_universes[1].hi / per_joint(de_scale_rad_s, n, "de_scale_rad_s")
        out_u = fis2.output_universes[0]
        lo, hi = out_u.lo, out_u.hi
    else:
        e_gain, de_gain, lo, hi = ones, ones, -1.0, 1.0
    f2, f1 = (fis2 or UNUSED_FIS2).tables, (fis1 or _UNUSED_FIS1).tables
    filtered = gain_time_constant_s is not None
    gamma = per_joint(config.gamma_nm, n, "gamma_nm")
    loop_max = phi_rule.loop_product_max(config.loop_gain_max, config.believed_delay_s, context.dt_s)
    bound = phi_rule.no_raise_bound(phi, context.dt_s * gamma * slope / loop_max)
    return ISMCParams(
        kp0_per_s=per_joint(config.kp_per_s, n, "kp_per_s"), ki0_per_s2=per_joint(config.ki_per_s2, n, "ki_per_s2"),
        gamma_nm=gamma, s_gain=s_gain, e_gain=e_gain, de_gain=de_gain,
        dt_s=float(context.dt_s), spread_kp=float(spreads[0]), spread_ki=float(spreads[1]), universe_lo=float(lo),
        universe_hi=float(hi), f1_max=f1_max, fuzzy_gains=fis2 is not None, fis2_swapped=bool(fis2_swapped),
        switch_mode=switch_mode, fis2_sign=float(fis2_sign), integrated=config.sliding_surface == "integrated",
        phi_rule=(phi_rule.RULE_OFF if config.phi_rule == "fixed" or switch_mode == SWITCH_SIGN
                  else phi_rule.RULE_PER_JOINT if config.phi_rule == "per_joint" else phi_rule.RULE_UNIFORM),
        loop_gain_max=loop_max, switch_slope=slope, phi0_rad_s=phi, phi_rule_bound=bound,
        gain_filtered=filtered,
        gain_alpha=context.dt_s / (gain_time_constant_s + context.dt_s) if filtered else ones,
        fis2_floats=f2[0], fis2_ints=f2[1], fis2_pieces=fuzzy.pieces_for_law(fis2),
        fis1_floats=f1[0], fis1_ints=f1[1],
        fis1_pieces=pieces if pieces is not None else _NO_PIECES)


#: FIS-2's input reading: the project's sign, the thesis's sign, or |e| with de signed by e
FIS2_PROJECT, FIS2_THESIS, FIS2_MAGNITUDE = 1.0, -1.0, 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def fis2_inputs(e, de, mode):
    """What FIS-2 reads for errors (e, de) (project sign): (e, de), (-e, -de) (the thesis's sign,
    e = q_d - q), or (|e|, sign(e) de) ("magnitude": |e| and d|e|/dt, the same in either sign)."""
    if mode == FIS2_MAGNITUDE:
        return (e, de) if e >= 0.0 else (-e, -de)
    return mode * e, mode * de


@numba.njit(cache=True, nogil=True, inline="always")
def ismc_law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, p, st, out):
    """Eqs. 3.51-3.60 for rows r0..r1 of a batch (B, n), with AFISMC's FIS-2 gains and FIS-1 switching.

    ``p`` is :class:`ISMCParams`, ``st`` :class:`ISMCState`; ``out`` (7, B, n) receives tau, s,
    tau_nominal, tau_switching, Kp, Ki, phi.  With fuzzy gains, Kp and Ki follow
    :func:`scheduled_gain` of FIS-2's outputs (0 where an input is not a number).  s is eq.
    3.53, or the integrated surface of eq. 3.52 (z advances by Kp (e_k - e_k-1) + Ki e_k dt at
    each tick's gains).  The switching function is sat(s/phi), sign(s) or FIS-1 / F1(U_hi); with
    the phi rule, phi is at least
    dt ||M0^-1|| Gamma u'(0) / loop_gain_max this tick.
    """
    n = q.shape[1]
    first = k == 0
    lo, hi = p.universe_lo, p.universe_hi
    int_e, e0, de0, z, e_prev, kp_f, ki_f = st.int_e, st.e0, st.de0, st.z, st.e_prev, st.kp_f, st.ki_f
    tau, s_out, tau0_out, tau1_out, kp_out, ki_out, phi_out = out[0], out[1], out[2], out[3], out[4], out[5], out[6]
    mu0, mu1, cut, pts, fout = st.fis_scratch
    for r in range(r0, r1):
        for i in range(n):
            e = q[r, i] - q_d[r, i]
            de = dq[r, i] - dq_d[r, i]
            if first:
                e0[r, i] = e
                de0[r, i] = de
                e_prev[r, i] = e
            kp, ki = p.kp0_per_s[i], p.ki0_per_s2[i]
            if p.fuzzy_gains:                                    # FIS-2, Tables 3.4 / 3.5
                fe, fde = fis2_inputs(e, de, p.fis2_sign)
                x0, x1 = fe * p.e_gain[i], fde * p.de_gain[i]
                # eval_fis, but where an input is not a number (a state gone NaN) both outputs are 0, as
                # where no rule fires (fuzzy.nan_outputs_zero in numpy), not the kernel's: so the kernel
                # is called only for a FIS-2 without pieces, the same choice every tick.  Chosen per
                # input (eval_fis), the call made the UR5e's AFISMC tick 1.85 times its mj_step against
                # 1.63 (measured), though it never ran; so did this written as a helper of fuzzy's.
                if not (x0 == x0 and x1 == x1):
                    fout[0, 0] = 0.0
                    fout[0, 1] = 0.0
                elif p.fis2_pieces.shape[0] > 1:
                    fuzzy.eval_piecewise2(x0, x1, p.fis2_pieces, fout, 0)
                else:
                    fuzzy.eval_one(x0, x1, p.fis2_floats, p.fis2_ints, mu0, mu1, cut, pts, fout, 0)
                y_kp, y_ki = (fout[0, 1], fout[0, 0]) if p.fis2_swapped else (fout[0, 0], fout[0, 1])
                kp_raw = scheduled_gain(kp, p.spread_kp, y_kp, lo, hi)
                ki_raw = scheduled_gain(ki, p.spread_ki, y_ki, lo, hi)
                if p.gain_filtered:                              # the schedule, slower than the loop
                    if first:
                        kp_f[r, i] = kp
                        ki_f[r, i] = ki
                    kp_f[r, i] += p.gain_alpha[i] * (kp_raw - kp_f[r, i])
                    ki_f[r, i] += p.gain_alpha[i] * (ki_raw - ki_f[r, i])
                    kp, ki = kp_f[r, i], ki_f[r, i]
                else:
                    kp, ki = kp_raw, ki_raw
            kp_out[r, i] = kp
            ki_out[r, i] = ki
            tau1_out[r, i] = ddq_d[r, i] - kp * de - ki * e     # v, kept here until tau0 is done
            if p.integrated:                                     # (3.52): z integrates the nominal loop
                z[r, i] += kp * (e - e_prev[r, i])
                s_out[r, i] = de - de0[r, i] + z[r, i]
                z[r, i] += ki * e * p.dt_s
                e_prev[r, i] = e
            else:                                                # (3.53)
                s_out[r, i] = de + kp * (e - e0[r, i]) + ki * int_e[r, i] - de0[r, i]
                int_e[r, i] += e * p.dt_s
        for i in range(n):
            t0 = N0[r, i]
            for j in range(n):
                t0 += M0[r, i, j] * tau1_out[r, j]
            tau0_out[r, i] = t0                                                          # (3.51)
        inv_norm = phi_rule.inverse_mass_norm(M0, r, n, p.phi_rule_bound, st.phi_work, st.chol) \
            if p.phi_rule else 0.0
        rows = False                                             # the per-joint rule's vector this tick
        uniform = p.phi_rule == phi_rule.RULE_PER_JOINT and inv_norm > 0.0     # need[0] holds the uniform rule's
        if uniform:
            raised = False
            for i in range(n):
                st.need[0, i] = p.dt_s * inv_norm * p.gamma_nm[i] * p.switch_slope / p.loop_gain_max
                raised = raised or st.need[0, i] > p.phi0_rad_s[i]
            if raised:
                phi_rule.inverse_row_sums(M0, r, n, st.work, st.need[1])
                for i in range(n):
                    st.need[1, i] *= p.dt_s * p.gamma_nm[i] * p.switch_slope / p.loop_gain_max
                rows = phi_rule.per_joint_wins(st.need[0], st.need[1], p.phi0_rad_s, n)
        for i in range(n):
            s_gain, phi = p.s_gain[i], p.phi0_rad_s[i]
            if p.phi_rule:                                       # discrete stability of the switching loop
                if rows:
                    need = st.need[1, i]
                elif uniform:
                    need = st.need[0, i]
                else:
                    need = p.dt_s * inv_norm * p.gamma_nm[i] * p.switch_slope / p.loop_gain_max
                if need > phi:
                    s_gain = s_gain * (phi / need)
                    phi = need
            phi_out[r, i] = phi
            x = s_out[r, i] * s_gain
            if p.switch_mode == SWITCH_SAT:                      # sat(s / phi)
                u = min(1.0, max(-1.0, x))
            elif p.switch_mode == SWITCH_SIGN:                   # sign(s)
                u = 0.0 if s_out[r, i] == 0.0 else (1.0 if s_out[r, i] > 0.0 else -1.0)
            elif p.switch_mode == SWITCH_FUZZY_PIECES:           # FIS-1, Table 3.3 (its exact pieces)
                u = fuzzy.eval_piecewise(x, p.fis1_pieces) / p.f1_max
            else:                                                # FIS-1, Table 3.3 (the kernel)
                fuzzy.eval_one(x, x, p.fis1_floats, p.fis1_ints, mu0, mu1, cut, pts, fout, 0)
                u = fout[0, 0] / p.f1_max
            tau1_out[r, i] = -p.gamma_nm[i] * u                                          # (3.55)
            tau[r, i] = tau0_out[r, i] + tau1_out[r, i]                                  # (3.60)


class ISMC(Controller):
    """Integral sliding mode control (eqs. 3.51-3.60); signals s (rad/s), the nominal and
    switching torques (N m) and the gains in use (1/s, 1/s^2)."""
    name = "ismc"
    Config = ISMCConfig
    SIGNAL_UNITS = {S: "rad/s", TAU_NOMINAL: "N m", TAU_SWITCHING: "N m", KP: "1/s", KI: "1/s^2",
                    PHI: "rad/s"}
    MODEL = "full"

    @staticmethod
    def params(config, context):
        return ismc_params(config, context)

    @staticmethod
    def initial_state(params, batch, n):
        return ISMCState(*np.zeros((7, batch, n)), fuzzy.scratch_arrays(), np.zeros((n + batch + 1, n)),
                         np.zeros((2, n, n)), np.zeros((2, n)), np.zeros((n, 2 * n)))

    # hooks of the numpy oracle (AFISMC replaces them) ---------------------------------------
    def gains(self, e: np.ndarray, de: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Ki) for this tick: constant for ISMC."""
        p = self.params_tuple
        return np.broadcast_to(p.kp0_per_s, e.shape), np.broadcast_to(p.ki0_per_s2, e.shape)

    def switching(self, s: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """The bounded switching function u(s) in [-1, 1]: sat(s/phi) or sign(s)."""
        if self.config.switching == "sign":
            return np.sign(s)
        return sat(s / phi)

    def boundary_layer(self, M0: np.ndarray) -> np.ndarray:
        """phi (B, n) in use: phi_rad_s, raised by the discrete stability rule where it applies."""
        p = self.params_tuple
        return phi_rule.boundary_layers(M0, p.phi0_rad_s, p.dt_s * p.gamma_nm * p.switch_slope / p.loop_gain_max,
                                        p.phi_rule)

    def law_numpy(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        st = self.state
        if self.ticks == 0:
            st.e0[...] = e
            st.de0[...] = de
            st.e_prev[...] = e
        kp, ki = self.gains(e, de)
        b = self.ctx.belief
        M0 = b.mass_matrix(q)
        v = ddq_d - kp * de - ki * e
        tau0 = np.einsum("...ij,...j->...i", M0, v) + b.bias(q, dq)                   # (3.51)
        if self.params_tuple.integrated:                                                # (3.52)
            st.z[...] += kp * (e - st.e_prev)
            s = de - st.de0 + st.z
            st.z[...] += ki * e * self.dt_s
            st.e_prev[...] = e
        else:
            s = de + kp * (e - st.e0) + ki * st.int_e - st.de0                          # (3.53)
            st.int_e[...] += e * self.dt_s
        phi = self.boundary_layer(M0)
        tau1 = -self.params_tuple.gamma_nm * self.switching(s, phi)                     # (3.55)
        sig = self.signals
        sig[S][...] = s
        sig[TAU_NOMINAL][...] = tau0
        sig[TAU_SWITCHING][...] = tau1
        sig[KP][...] = kp
        sig[KI][...] = ki
        sig[PHI][...] = phi
        return self.tick_done(tau0 + tau1)            # (3.60)

    law = staticmethod(ismc_law)
    TUNABLE = {"kp_per_s": "gain", "ki_per_s2": "gain", "gamma_nm": "gain"}
    #: the boundary layer phi (rad/s, searched like a gain) and the phi rule's largest loop product
    #: (afismc.controllers.phi_rule; the loop is stable below 2), with ``[tuning] search_also``
    TUNABLE_ON_REQUEST = {"phi_rad_s": "gain", "loop_gain_max": (0.1, 1.9, "linear")}
