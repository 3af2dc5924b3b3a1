"""Adaptive fuzzy integral sliding mode control (AFISMC), thesis §3.2.2, Figs. 3.5-3.7.

ISMC (see :mod:`afismc.controllers.ismc`) with two fuzzy blocks per joint.  The thesis does not
say how the fuzzy outputs enter the law; this is the reading used (the docs' *Readings* page), every scale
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
The scheduled gains enter tau_0 (3.51) and s at every tick.  With the default surface
(``sliding_surface = "integrated"``, eq. 3.52's integral term integrated at each tick's gains)
ds/dt = de/dt + Kp de + Ki e holds for any schedule; with ``"eq3.53"`` (the closed form, which
uses the current gains) ds/dt gains terms in dKp/dt and dKi/dt that the switching part must
absorb (the report's mechanism section measures the chattering that makes).
With ``fuzzy_switching = false`` and ``fuzzy_gains = false`` AFISMC is ISMC exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from afismc.config import param, per_joint
from afismc.controllers import fuzzy
from afismc.controllers.ismc import (
    FIS2_MAGNITUDE,
    FIS2_PROJECT,
    FIS2_THESIS,
    ISMC,
    ISMCConfig,
    ISMCParams,
    ismc_params,
)
from afismc.controllers.schedule import scheduled_gain
from afismc.errors import ConfigError


@dataclass(frozen=True)
class AFISMCConfig(ISMCConfig):
    """ISMC's gains plus the two fuzzy blocks' scales (FIS-1 shapes the switching, FIS-2
    schedules Kp and Ki); with both switched off AFISMC is ISMC exactly."""
    e_scale_rad: tuple[float, ...] = param((0.1,), ge=1e-9, doc="|e| that maps to FIS-2's universe edge, rad "
                                           "(the default reading: experiments/readings.toml's rule)")
    de_scale_rad_s: tuple[float, ...] = param((1.0,), ge=1e-9, doc="|de| that maps to FIS-2's universe edge, rad/s")
    spread_kp: float = param(0.5, ge=0.0, lt=1.0, doc="Kp varies within Kp_base (1 +/- spread), 1 (a fraction)")
    spread_ki: float = param(0.5, ge=0.0, lt=1.0, doc="Ki varies within Ki_base (1 +/- spread), 1 (a fraction)")
    universe: fuzzy.Universe = param(fuzzy.Universe(), doc="the universe of both systems' inputs and outputs, "
                                     "1 (normalised; the scales above give it units)")
    fuzzy_switching: bool = param(True, doc="FIS-1 replaces sat(s/phi) (false: ISMC's switching)")
    fuzzy_gains: bool = param(True, doc="FIS-2 schedules Kp and Ki (false: ISMC's constant gains)")
    gain_filter: Literal["none", "loop"] = param(
        "loop", doc="loop: the scheduled gains pass a first-order filter with the nominal loop's time "
                    "constant 1/sqrt(Ki_base) (a schedule slower than the loop it schedules); none: raw")
    fis2_sign: Literal["project", "thesis", "magnitude"] = param(
        "project", doc="the errors FIS-2 reads: project (e, de) with e = q - q_d; thesis (-e, -de), e = q_d - q "
                       "(§3.2.1 after eq. 3.51); magnitude (|e|, sign(e) de): |e| and whether it grows")
    fis2_targets: Literal["as_named", "swapped"] = param(
        "as_named", doc="which law gain each table schedules: as_named, Table 3.4 (K_p) the gain on de and "
                        "Table 3.5 (K_i) the gain on e, as eq. 3.53 names them; swapped, Table 3.4 the gain on e "
                        "and Table 3.5 the gain on de, as eq. 3.51 names the gain on e K_p")


def afismc_params(config: AFISMCConfig, context) -> ISMCParams:
    """The law's parameters: ISMC's, with the fuzzy systems the config switches on."""
    u = config.universe
    if not (u.lo < 0 < u.hi):
        raise ConfigError(f"afismc.universe must contain 0 (lo < 0 < hi), got [{u.lo}, {u.hi}]")
    return ismc_params(config, context,
                       fis1=fuzzy.fis1(u, u) if config.fuzzy_switching else None,
                       fis2=fuzzy.fis2(u, u, u, u) if config.fuzzy_gains else None,
                       e_scale_rad=config.e_scale_rad, de_scale_rad_s=config.de_scale_rad_s,
                       spreads=(config.spread_kp, config.spread_ki),
                       fis2_sign={"project": FIS2_PROJECT, "thesis": FIS2_THESIS,
                                  "magnitude": FIS2_MAGNITUDE}[config.fis2_sign],
                       gain_time_constant_s=(1.0 / np.sqrt(per_joint(config.ki_per_s2, context.n_joints, "ki_per_s2"))
                                             if config.gain_filter == "loop" else None),
                       fis2_swapped=config.fis2_targets == "swapped")


class AFISMC(ISMC):
    """Adaptive fuzzy ISMC: ISMC's law with FIS-1 switching and FIS-2 gains (module docstring)."""
    name = "afismc"
    Config = AFISMCConfig

    @staticmethod
    def params(config, context):
        return afismc_params(config, context)

    def __init__(self, config: AFISMCConfig, context):
        u = config.universe
        #: the two fuzzy systems (for the numpy oracle; the compiled law reads their tables)
        self.fis1 = fuzzy.fis1(u, u)
        self.fis2 = fuzzy.fis2(u, u, u, u)
        super().__init__(config, context)

    def gains(self, e, de):
        if not self.config.fuzzy_gains:
            return super().gains(e, de)
        c, p = self.config, self.params_tuple
        if p.fis2_sign == FIS2_MAGNITUDE:
            sign = np.where(e >= 0.0, 1.0, -1.0)
            fe, fde = sign * e, sign * de
        else:
            fe, fde = p.fis2_sign * e, p.fis2_sign * de
        x0, x1 = fe * p.e_gain, fde * p.de_gain
        kp_out, ki_out = fuzzy.nan_outputs_zero(x0, x1, self.fis2(x0, x1))      # the compiled law's rule
        if p.fis2_swapped:
            kp_out, ki_out = ki_out, kp_out
        kp = scheduled_gain(p.kp0_per_s, c.spread_kp, kp_out, c.universe.lo, c.universe.hi)
        ki = scheduled_gain(p.ki0_per_s2, c.spread_ki, ki_out, c.universe.lo, c.universe.hi)
        if not p.gain_filtered:
            return kp, ki
        st = self.state
        if self.ticks == 0:
            st.kp_f[...] = p.kp0_per_s
            st.ki_f[...] = p.ki0_per_s2
        st.kp_f[...] += p.gain_alpha * (kp - st.kp_f)
        st.ki_f[...] += p.gain_alpha * (ki - st.ki_f)
        return st.kp_f.copy(), st.ki_f.copy()

    def switching(self, s, phi):
        if not self.config.fuzzy_switching:
            return super().switching(s, phi)
        u = self.config.universe
        (out,) = self.fis1(s * (u.hi / phi))
        return out / float(self.fis1(np.array(u.hi))[0])


#: The reading of the first release (named so that it stays reachable): the sliding variable by
#: eq. 3.53 with each tick's scheduled gains, phi fixed, FIS-2 reading (e, de) in the project's
#: sign with e at 0.01 rad and de at 0.1 rad/s at its universe's edge, gains unfiltered.  It
#: chatters whenever a run has a transient (the report measures why).
READING_2019_LITERAL: dict[str, dict] = {
    "ismc": {"sliding_surface": "eq3.53", "phi_rule": "fixed"},
    "afismc": {"sliding_surface": "eq3.53", "phi_rule": "fixed", "fis2_sign": "project", "gain_filter": "none",
               "e_scale_rad": (0.01,), "de_scale_rad_s": (0.1,)},
}
#: The readings map's baseline, the default of the release before it (experiments/readings.toml):
#: eq. 3.52's integrated surface, the per-tick phi rule, FIS-2 reading |e| and whether it grows at
#: 0.01 rad and 0.1 rad/s, the scheduled gains filtered at the loop's time constant.
READING_BASELINE: dict[str, dict] = {
    "ismc": {"sliding_surface": "integrated", "phi_rule": "discrete_stability"},
    "afismc": {"sliding_surface": "integrated", "phi_rule": "discrete_stability", "fis2_sign": "magnitude",
               "gain_filter": "loop", "e_scale_rad": (0.01,), "de_scale_rad_s": (0.1,)},
}
#: The default reading, picked by the rule stated in experiments/readings.toml (on the design set
#: only): the baseline with FIS-2's inputs scaled to the motion (0.1 rad, 1 rad/s at the universe's
#: edge) and read in the project's sign, (e, de) with e = q - q_d.
READING_DEFAULT: dict[str, dict] = {
    "ismc": {"sliding_surface": "integrated", "phi_rule": "discrete_stability"},
    "afismc": {"sliding_surface": "integrated", "phi_rule": "discrete_stability", "fis2_sign": "project",
               "gain_filter": "loop", "e_scale_rad": (0.1,), "de_scale_rad_s": (1.0,)},
}
