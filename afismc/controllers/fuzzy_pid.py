"""Fuzzy-scheduled PID and FOPID (Mamdani max-min, centroid), after Mohammed et al. (2016).

The gains Kp and Ki of a PID (:mod:`afismc.controllers.pid`) or a FOPID
(:mod:`afismc.controllers.fopid`) are scheduled every tick by a two-input Mamdani system of
(e, de), AND = min, aggregation = max, centroid: the thesis's FIS-2 (Tables 3.4 and 3.5, the
rule base AFISMC uses), so that every fuzzy controller in a comparison shares one rule base and
one schedule (:func:`afismc.controllers.schedule.scheduled_gain`):

    Kp = Kp_base (1 - spread_kp + 2 spread_kp y_kp),   Ki = Ki_base (1 - spread_ki + 2 spread_ki y_ki)

with y the defuzzified output normalised to [0, 1].  e and de are scaled so that
``e_scale_rad`` and ``de_scale_rad_s`` reach the universe edge; Kd stays fixed.  e = de = 0 gives
the base gains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from afismc.controllers import fuzzy
from afismc.controllers.fopid import FOPID, FOPIDConfig, fopid_params
from afismc.controllers.pid import PID, PIDConfig, pid_params
from afismc.controllers.schedule import ScheduleConfig, fis2_schedule, scheduled_gain
from afismc.signals import KI, KP, TAU_NOMINAL


class _FuzzyGains:
    """The numpy oracle's gain schedule (the compiled law reads the same from its params)."""
    config: Any                                # (the Controller's, which this mixes into)
    params_tuple: Any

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
class FuzzyPIDConfig(PIDConfig, ScheduleConfig):
    """PID gains plus FIS-2's schedule of Kp and Ki."""


class FuzzyPID(_FuzzyGains, PID):
    """PID with Kp and Ki scheduled by FIS-2; signals tau_nominal (N m), kp (N m/rad), ki."""
    name = "fuzzy_pid"
    Config = FuzzyPIDConfig
    SIGNAL_UNITS = {TAU_NOMINAL: "N m", KP: "N m/rad", KI: "N m/(rad s)"}

    @staticmethod
    def params(config, context):
        return pid_params(config, context, fis2_schedule(config, context), n_signals=3)


@dataclass(frozen=True)
class FOFuzzyPIDConfig(FOPIDConfig, ScheduleConfig):
    """FOPID gains and orders plus FIS-2's schedule of Kp and Ki."""


class FOFuzzyPID(_FuzzyGains, FOPID):
    """FOPID with Kp and Ki scheduled by FIS-2; signals tau_nominal (N m), kp, ki."""
    name = "fo_fuzzy_pid"
    Config = FOFuzzyPIDConfig

    @staticmethod
    def params(config, context):
        return fopid_params(config, context, fis2_schedule(config, context))

