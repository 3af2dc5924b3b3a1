"""Adaptive fuzzy integral sliding mode control (AFISMC), thesis §3.2.2, Figs. 3.5-3.7.

ISMC (see :mod:`afismc.controllers.ismc`) with two fuzzy blocks per joint.  The thesis does not
say how the fuzzy outputs enter the law; this is the reading used (REFERENCE §2), every scale
being configuration:

FIS-1 (Table 3.3) shapes the switching action.  Its input is s scaled so that |s| = phi reaches
the universe edge, x = s * U_hi / phi (clipped to the universe); its output, normalised by its
own largest value (the output at x = U_hi, so that the action spans [-1, 1] as sat does),
replaces sat(s/phi):

    tau_1 = -Gamma * F1(s * U_hi / phi) / F1(U_hi)

FIS-2 (Tables 3.4, 3.5) schedules the gains of eqs. 3.51/3.53 from (e, de), each scaled so that
``e_scale_rad`` and ``de_scale_rad_s`` reach the universe edge.  With y the defuzzified output
on the normalised universe, y = (out - lo) / (hi - lo) in [0, 1]:

    Kp = Kp_base * (1 - spread_kp + 2 spread_kp y_kp)
    Ki = Ki_base * (1 - spread_ki + 2 spread_ki y_ki)

so e = de = 0 (rule Z/Z -> PM, y = 0.5) gives exactly the ISMC base gains, shared with ISMC.
The scheduled gains enter tau_0 (3.51) and s (3.53) at every tick; since s uses the current
gains, ds/dt gains terms in dKp/dt and dKi/dt that the switching part must absorb.
With ``fuzzy_switching = false`` and ``fuzzy_gains = false`` AFISMC is ISMC exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import fuzzy
from ..config import ConfigError, param, per_joint
from .ismc import ISMC, ISMCConfig


@dataclass(frozen=True)
class AFISMCConfig(ISMCConfig):
    e_scale_rad: tuple[float, ...] = param((0.01,), gt=0.0, doc="|e| that maps to the universe edge")
    de_scale_rad_s: tuple[float, ...] = param((0.1,), gt=0.0, doc="|de| that maps to the universe edge")
    spread_kp: float = param(0.5, ge=0.0, lt=1.0, doc="Kp varies within Kp_base (1 +/- spread)")
    spread_ki: float = param(0.5, ge=0.0, lt=1.0, doc="Ki varies within Ki_base (1 +/- spread)")
    universe: fuzzy.Universe = fuzzy.Universe()
    fuzzy_switching: bool = True
    fuzzy_gains: bool = True


class AFISMC(ISMC):
    name = "afismc"
    Config = AFISMCConfig

    def __init__(self, config: AFISMCConfig, context):
        n = context.n_joints
        u = config.universe
        if not (u.lo < 0 < u.hi):
            raise ConfigError(f"afismc.universe must contain 0 (lo < 0 < hi), got [{u.lo}, {u.hi}]")
        self.fis1 = fuzzy.fis1(u, u)
        self.fis2 = fuzzy.fis2(u, u, u, u)
        self._edge = u.hi
        self._f1_max = float(self.fis1(np.array(u.hi))[0])
        self.e_scale = per_joint(config.e_scale_rad, n, "e_scale_rad")
        self.de_scale = per_joint(config.de_scale_rad_s, n, "de_scale_rad_s")
        super().__init__(config, context)

    def _kernel_args(self) -> dict:
        c = self.config
        return {"fis2": self.fis2 if c.fuzzy_gains else None, "fis1": self.fis1 if c.fuzzy_switching else None,
                "e_gain": self._edge / self.e_scale,
                "de_gain": self._edge / self.de_scale, "spreads": (c.spread_kp, c.spread_ki),
                "universe": (c.universe.lo, c.universe.hi), "f1_max": self._f1_max}

    def gains(self, e, de):
        if not self.config.fuzzy_gains:
            return super().gains(e, de)
        u = self.config.universe
        kp_out, ki_out = self.fis2(e * (self._edge / self.e_scale), de * (self._edge / self.de_scale))
        y_kp = (kp_out - u.lo) / (u.hi - u.lo)
        y_ki = (ki_out - u.lo) / (u.hi - u.lo)
        c = self.config
        kp = self.kp0 * (1.0 - c.spread_kp + 2.0 * c.spread_kp * y_kp)
        ki = self.ki0 * (1.0 - c.spread_ki + 2.0 * c.spread_ki * y_ki)
        return kp, ki

    def switching(self, s):
        if not self.config.fuzzy_switching:
            return super().switching(s)
        (out,) = self.fis1(s * (self._edge / self.phi))
        return out / self._f1_max
