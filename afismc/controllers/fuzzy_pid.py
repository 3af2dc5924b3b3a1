"""Fuzzy-scheduled PID and FOPID (Mamdani max-min, centroid), after Mohammed et al. (2016).

The gains Kp and Ki of a PID (:mod:`afismc.controllers.pid`) or a FOPID
(:mod:`afismc.controllers.fopid`) are scheduled every tick by a two-input Mamdani system of
(e, de), AND = min, aggregation = max, centroid: the thesis's FIS-2 (Tables 3.4 and 3.5, the
rule base AFISMC uses), so that every fuzzy controller in a comparison shares one rule base.
As in AFISMC, with y the defuzzified output normalised to [0, 1]:

    Kp = Kp_base (1 - spread_kp + 2 spread_kp y_kp),   Ki = Ki_base (1 - spread_ki + 2 spread_ki y_ki)

e and de are scaled so that ``e_scale_rad`` and ``de_scale_rad_s`` reach the universe edge; Kd
stays fixed.  e = de = 0 gives the base gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import fuzzy
from ..config import param, per_joint
from .fopid import FOPID, FOPIDConfig
from .pid import PID, PIDConfig


@dataclass(frozen=True)
class _Schedule:
    e_scale_rad: tuple[float, ...] = param((0.01,), gt=0.0, doc="|e| that maps to the universe edge")
    de_scale_rad_s: tuple[float, ...] = param((0.1,), gt=0.0, doc="|de| that maps to the universe edge")
    spread_kp: float = param(0.5, ge=0.0, lt=1.0, doc="Kp varies within Kp_base (1 +/- spread)")
    spread_ki: float = param(0.5, ge=0.0, lt=1.0, doc="Ki varies within Ki_base (1 +/- spread)")
    universe: fuzzy.Universe = fuzzy.Universe()


class _FuzzyGains:
    """Gain scheduling by FIS-2 (mixed in before a PID-family controller)."""

    def __init__(self, config, context):
        u = config.universe
        n = context.n_joints
        self.fis = fuzzy.fis2(u, u, u, u)
        self._e_gain = u.hi / per_joint(config.e_scale_rad, n, "e_scale_rad")
        self._de_gain = u.hi / per_joint(config.de_scale_rad_s, n, "de_scale_rad_s")
        super().__init__(config, context)

    def gains(self, e, de):
        c = self.config
        u = c.universe
        x0 = np.ascontiguousarray(e * self._e_gain).reshape(-1)
        x1 = np.ascontiguousarray(de * self._de_gain).reshape(-1)
        out = np.empty((x0.size, 2))
        self.fis.evaluate_into(x0, x1, out)
        y = (out - u.lo) / (u.hi - u.lo)
        y_kp, y_ki = y[:, 0].reshape(e.shape), y[:, 1].reshape(e.shape)
        kp = self.kp * (1.0 - c.spread_kp + 2.0 * c.spread_kp * y_kp)
        ki = self.ki * (1.0 - c.spread_ki + 2.0 * c.spread_ki * y_ki)
        return kp, ki


@dataclass(frozen=True)
class FuzzyPIDConfig(PIDConfig, _Schedule):
    pass


class FuzzyPID(_FuzzyGains, PID):
    name = "fuzzy_pid"
    Config = FuzzyPIDConfig
    SIGNALS = ("tau_nominal", "kp", "ki")


@dataclass(frozen=True)
class FOFuzzyPIDConfig(FOPIDConfig, _Schedule):
    pass


class FOFuzzyPID(_FuzzyGains, FOPID):
    name = "fo_fuzzy_pid"
    Config = FOFuzzyPIDConfig
