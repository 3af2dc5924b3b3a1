"""FIS-2's gain schedule, once: the thesis's Tables 3.4 and 3.5 schedule Kp and Ki (§3.2.2.2).

    K = K_base (1 - spread + 2 spread y),   y = (out - lo) / (hi - lo)

with ``out`` FIS-2's defuzzified output and [lo, hi] its output universe, so that y = 1/2 (rule
Z/Z -> PM) gives K_base.  :func:`scheduled_gain` is the one definition; AFISMC
(:mod:`afismc.controllers.ismc`), the fuzzy PIDs (:mod:`afismc.controllers.fuzzy_pid`) and the
numpy oracles call it.  :class:`GainSchedule` is what a compiled PID reads of it,
:class:`ScheduleConfig` the fuzzy PIDs' config fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from afismc.config import param, per_joint
from afismc.controllers import fuzzy
from afismc.jit import numba


@numba.njit(cache=True, nogil=True, inline="always")
def scheduled_gain(base, spread, fis_out, lo, hi):
    """K = K_base (1 - spread + 2 spread y), y = (out - lo) / (hi - lo) (the module docstring)."""
    return base * (1.0 - spread + 2.0 * spread * (fis_out - lo) / (hi - lo))


@dataclass(frozen=True)
class ScheduleConfig:
    """FIS-2's input scales and the gains' spread (the fuzzy PIDs' config fields)."""
    e_scale_rad: tuple[float, ...] = param((0.01,), ge=1e-9, doc="|e| that maps to FIS-2's universe edge, rad")
    de_scale_rad_s: tuple[float, ...] = param((0.1,), ge=1e-9, doc="|de| that maps to FIS-2's universe edge, rad/s")
    spread_kp: float = param(0.5, ge=0.0, lt=1.0, doc="Kp varies within Kp_base (1 +/- spread), 1 (a fraction)")
    spread_ki: float = param(0.5, ge=0.0, lt=1.0, doc="Ki varies within Ki_base (1 +/- spread), 1 (a fraction)")
    universe: fuzzy.Universe = param(fuzzy.Universe(), doc="FIS-2's universe of inputs and outputs, 1 (normalised)")


class GainSchedule(NamedTuple):
    """FIS-2 scheduling of Kp and Ki (``active`` false: constant gains); see :func:`scheduled_gain`."""
    active: bool
    e_gain: np.ndarray             # U_hi / e_scale, 1/rad
    de_gain: np.ndarray            # U_hi / de_scale, s/rad
    spread_kp: float
    spread_ki: float
    universe_lo: float
    universe_hi: float
    fis2_floats: np.ndarray
    fis2_ints: np.ndarray
    fis2_pieces: np.ndarray        # fuzzy.piecewise_table2, or fuzzy.NO_PIECES2 (the kernel)


#: FIS-2's tables, of the types a law that schedules nothing still passes
UNUSED_FIS2 = fuzzy.fis2()


def no_schedule(n: int) -> GainSchedule:
    """The schedule of constant gains."""
    f, i = UNUSED_FIS2.tables
    return GainSchedule(active=False, e_gain=np.ones(n), de_gain=np.ones(n), spread_kp=0.0, spread_ki=0.0,
                        universe_lo=-1.0, universe_hi=1.0, fis2_floats=f, fis2_ints=i, fis2_pieces=fuzzy.NO_PIECES2)


def fis2_schedule(config: ScheduleConfig, context) -> GainSchedule:
    """FIS-2 on the config's universe and scales, as a law's :class:`GainSchedule`."""
    u = config.universe
    n = context.n_joints
    system = fuzzy.fis2(u, u, u, u)
    f, i = system.tables
    return GainSchedule(active=True, e_gain=u.hi / per_joint(config.e_scale_rad, n, "e_scale_rad"),
                        de_gain=u.hi / per_joint(config.de_scale_rad_s, n, "de_scale_rad_s"),
                        spread_kp=float(config.spread_kp), spread_ki=float(config.spread_ki), universe_lo=float(u.lo),
                        universe_hi=float(u.hi), fis2_floats=f, fis2_ints=i,
                        fis2_pieces=fuzzy.pieces_for_law(system))


@numba.njit(cache=True, nogil=True, inline="always")
def scheduled_gains(sch, i, e, de, kp, ki, scratch):
    """(Kp, Ki) of joint i: scheduled by FIS-2 of (e, de) when ``sch.active``, else (kp, ki)."""
    if not sch.active:
        return kp, ki
    mu0, mu1, cut, pts, fout = scratch
    fuzzy.eval_fis(e * sch.e_gain[i], de * sch.de_gain[i], sch.fis2_floats, sch.fis2_ints, sch.fis2_pieces,
                   mu0, mu1, cut, pts, fout, 0)
    return (scheduled_gain(kp, sch.spread_kp, fout[0, 0], sch.universe_lo, sch.universe_hi),
            scheduled_gain(ki, sch.spread_ki, fout[0, 1], sch.universe_lo, sch.universe_hi))
