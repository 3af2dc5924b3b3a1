"""Fuzzy-scheduled PID and FOPID (Mamdani max-min, centroid), after Mohammed et al. (2016).

The gains Kp and Ki of a PID (:mod:`afismc.controllers.pid`) or a FOPID
(:mod:`afismc.controllers.fopid`) are scheduled every tick by a two-input Mamdani system of
(e, de), AND = min, aggregation = max, centroid: the thesis's FIS-2 (Tables 3.4 and 3.5, the
rule base AFISMC uses), so that every fuzzy controller in a comparison shares one rule base and
one schedule (:func:`afismc.controllers.ismc.scheduled_gain`):

    Kp = Kp_base (1 - spread_kp + 2 spread_kp y_kp),   Ki = Ki_base (1 - spread_ki + 2 spread_ki y_ki)

with y the defuzzified output normalised to [0, 1].  e and de are scaled so that
``e_scale_rad`` and ``de_scale_rad_s`` reach the universe edge; Kd stays fixed.  e = de = 0 gives
the base gains.
"""

from __future__ import annotations

from dataclasses import dataclass

from afismc.config import param, per_joint
from afismc.controllers import fuzzy
from afismc.controllers.fopid import FOPID, FOPIDConfig, fopid_params
from afismc.controllers.ismc import scheduled_gain
from afismc.controllers.pid import PID, GainSchedule, PIDConfig, pid_params


@dataclass(frozen=True)
class _Schedule:
    e_scale_rad: tuple[float, ...] = param((0.01,), ge=1e-9, doc="|e| that maps to FIS-2's universe edge, rad")
    de_scale_rad_s: tuple[float, ...] = param((0.1,), ge=1e-9, doc="|de| that maps to FIS-2's universe edge, rad/s")
    spread_kp: float = param(0.5, ge=0.0, lt=1.0, doc="Kp varies within Kp_base (1 +/- spread), 1 (a fraction)")
    spread_ki: float = param(0.5, ge=0.0, lt=1.0, doc="Ki varies within Ki_base (1 +/- spread), 1 (a fraction)")
    universe: fuzzy.Universe = param(fuzzy.Universe(), doc="FIS-2's universe of inputs and outputs, 1 (normalised)")


def fis2_schedule(config, context) -> GainSchedule:
    """FIS-2 on the config's universe and scales, as the law's :class:`GainSchedule`."""
    u = config.universe
    n = context.n_joints
    f, i = fuzzy.fis2(u, u, u, u).tables
    return GainSchedule(True, u.hi / per_joint(config.e_scale_rad, n, "e_scale_rad"),
                        u.hi / per_joint(config.de_scale_rad_s, n, "de_scale_rad_s"),
                        float(config.spread_kp), float(config.spread_ki), float(u.lo), float(u.hi), f, i)


class _FuzzyGains:
    """The numpy oracle's gain schedule (the compiled law reads the same from its params)."""

    def gains(self, e, de):
        c, sch = self.config, self.params_tuple.schedule
        kp_out, ki_out = self.fis(e * sch.e_gain, de * sch.de_gain)
        return (scheduled_gain(self.params_tuple.kp, c.spread_kp, kp_out, sch.universe_lo, sch.universe_hi),
                scheduled_gain(self.params_tuple.ki, c.spread_ki, ki_out, sch.universe_lo, sch.universe_hi))

    @property
    def fis(self) -> fuzzy.FuzzySystem:
        u = self.config.universe
        return fuzzy.fis2(u, u, u, u)


@dataclass(frozen=True)
class FuzzyPIDConfig(PIDConfig, _Schedule):
    """PID gains plus FIS-2's schedule of Kp and Ki."""


class FuzzyPID(_FuzzyGains, PID):
    """PID with Kp and Ki scheduled by FIS-2; signals tau_nominal (N m), kp (N m/rad), ki."""
    name = "fuzzy_pid"
    Config = FuzzyPIDConfig
    SIGNALS = ("tau_nominal", "kp", "ki")
    SIGNAL_UNITS = {"tau_nominal": "N m", "kp": "N m/rad", "ki": "N m/(rad s)"}

    @staticmethod
    def params(config, context):
        return pid_params(config, context, fis2_schedule(config, context), n_signals=3)


@dataclass(frozen=True)
class FOFuzzyPIDConfig(FOPIDConfig, _Schedule):
    """FOPID gains and orders plus FIS-2's schedule of Kp and Ki."""


class FOFuzzyPID(_FuzzyGains, FOPID):
    """FOPID with Kp and Ki scheduled by FIS-2; signals tau_nominal (N m), kp, ki."""
    name = "fo_fuzzy_pid"
    Config = FOFuzzyPIDConfig

    @staticmethod
    def params(config, context):
        return fopid_params(config, context, fis2_schedule(config, context))

