"""Uncertainty and disturbance, all seeded and stated in the run's output.

(a) plant parameters: the chosen links' masses and inertias x (1 + delta) (the belief is
    unchanged); ``param_spread`` > 0 draws each link's delta uniformly in
    [delta - spread, delta + spread] from the case's seed (Monte Carlo);
(b) a matched input disturbance at the actuators: the motors deliver (1 + input_gain_error) times
    the commanded torque, and an external torque d(t) (constant or sine) acts at the joints, its
    amplitudes drawn per run when ``disturbance_spread`` > 0;
(c) encoder noise: Gaussian, on the measured angles (rad) and velocities (rad/s).
Joint friction (viscous, Coulomb) is a plant option (:class:`afismc.sim.plant.PlantOptions`).

The thesis's "+20 %" rows use ``THESIS_20_PERCENT``: masses and inertias of all links x 1.2
(Fig. 4.11: a11 with 20 % uncertainty) and motors that deliver 20 % less than commanded
("20 % of the input signal"), compounding to a plant 1.5 times heavier relative to its torque.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from afismc.config import param, per_joint
from afismc.errors import ConfigError
from afismc.robots import robot_of
from afismc.sim.plant import PlantOptions


@dataclass(frozen=True)
class UncertaintyConfig:
    """How the true plant differs from the belief, and what disturbs and blurs it (module docstring)."""
    param_delta: float = param(0.0, gt=-1.0, le=100.0, doc="relative change of link masses and inertias, 1")
    param_spread: float = param(0.0, ge=0.0, lt=1.0, doc="half-width of a uniform draw around delta, 1")
    param_links: tuple[int, ...] = param((0,), ge=0, doc="1-based links affected; 0 = all")
    input_gain_error: float = param(0.0, gt=-1.0, le=1.0, doc="delivered = (1 + this) * commanded, 1")
    disturbance: Literal["none", "constant", "sine", "square"] = param(
        "none", doc="the external joint torque's shape: constant, sin(2 pi f t), or its sign (a load that switches)")
    disturbance_nm: tuple[float, ...] = param((0.0,), ge=-1e6, le=1e6, doc="amplitude of d(t) per joint")
    disturbance_hz: float = param(1.0, ge=0.0, doc="frequency of a sine disturbance, Hz")
    disturbance_spread: float = param(0.0, ge=0.0, le=1.0,
                                      doc="each joint's amplitude x (1 + uniform(-spread, spread)), drawn per run, 1")
    noise_q_rad: float = param(0.0, ge=0.0, le=1.0, doc="standard deviation of encoder angle noise")
    noise_dq_rad_s: float = param(0.0, ge=0.0, le=100.0, doc="standard deviation of velocity measurement noise")

    def label(self) -> str:
        """A short human description, for tables."""
        parts = []
        if self.param_delta or self.param_spread:
            s = f"params {self.param_delta:+.0%}"
            if self.param_spread:
                s += f" +/- {self.param_spread:.0%}"
            parts.append(s)
        if self.input_gain_error:
            parts.append(f"input gain {self.input_gain_error:+.0%}")
        if self.disturbance != "none":
            parts.append(f"{self.disturbance} disturbance"
                         + (f" +/- {self.disturbance_spread:.0%}" if self.disturbance_spread else ""))
        if self.noise_q_rad or self.noise_dq_rad_s:
            parts.append("encoder noise")
        return ", ".join(parts) or "none"


THESIS_20_PERCENT = UncertaintyConfig(param_delta=0.2, input_gain_error=-0.2)


def link_scales(unc: UncertaintyConfig, n_links: int, rng: np.random.Generator) -> np.ndarray:
    """Factor on each link's mass and inertia, shape (n_links,)."""
    affected = np.zeros(n_links, dtype=bool)
    if unc.param_links == (0,):
        affected[:] = True
    else:
        for j in unc.param_links:
            if not 1 <= j <= n_links:
                raise ConfigError(f"uncertainty.param_links: link {j} does not exist; allowed: 1..{n_links} or 0")
            affected[j - 1] = True
    delta = np.full(n_links, unc.param_delta)
    if unc.param_spread:
        delta = delta + rng.uniform(-unc.param_spread, unc.param_spread, n_links)
    if np.any(1 + delta <= 0):
        raise ConfigError("uncertainty: param_delta - param_spread must stay above -1")
    return np.where(affected, 1.0 + delta, 1.0)


def scaled_plant(options: PlantOptions, scales: np.ndarray) -> PlantOptions:
    """``options`` with each link's mass and inertia multiplied by ``scales`` (n_links,), on top
    of the options' own scales."""
    n = len(robot_of(options).links)
    mass = per_joint(options.mass_scale, n, "plant.mass_scale") * scales
    inertia = per_joint(options.inertia_scale, n, "plant.inertia_scale") * scales
    return dataclasses.replace(options, mass_scale=tuple(mass), inertia_scale=tuple(inertia))


def disturbance_amplitude_nm(unc: UncertaintyConfig, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Amplitude of d(t) per joint, N m, (n,); drawn from ``rng`` when ``disturbance_spread`` > 0
    (zeros, and nothing drawn, without a disturbance)."""
    amp = per_joint(unc.disturbance_nm, n, "uncertainty.disturbance_nm")     # checked even when unused
    if unc.disturbance == "none":
        return np.zeros(n)
    if unc.disturbance_spread:
        if rng is None:
            raise ValueError("disturbance_spread needs the run's random generator")
        amp = amp * (1.0 + rng.uniform(-unc.disturbance_spread, unc.disturbance_spread, n))
    return amp


def disturbance_wave(unc: UncertaintyConfig, t_s: np.ndarray) -> np.ndarray:
    """d(t) / amplitude at times ``t_s`` (s), (N,): 0 (none), 1 (constant), sin(2 pi f t) or its
    sign (square; +1 at the sine's zeros, so the wave starts at +1)."""
    t = np.asarray(t_s, dtype=float)
    if unc.disturbance == "none":
        return np.zeros(t.shape)
    if unc.disturbance == "constant":
        return np.ones(t.shape)
    wave = np.sin(2 * np.pi * unc.disturbance_hz * t)
    if unc.disturbance == "square":
        return np.where(wave >= 0.0, 1.0, -1.0)
    return wave


def disturbance_nm(unc: UncertaintyConfig, t_s: np.ndarray, n: int,
                   rng: np.random.Generator | None = None) -> np.ndarray:
    """External joint torque d(t) = amplitude x wave, N m, shape (len(t_s), n)."""
    return disturbance_amplitude_nm(unc, n, rng) * disturbance_wave(unc, t_s)[:, None]


def measurement_noise(unc: UncertaintyConfig, n_steps: int, n: int, rng: np.random.Generator):
    """(angle noise rad, velocity noise rad/s), each (n_steps, n); zeros without noise."""
    nq = rng.normal(0.0, unc.noise_q_rad, (n_steps, n)) if unc.noise_q_rad else np.zeros((n_steps, n))
    nd = rng.normal(0.0, unc.noise_dq_rad_s, (n_steps, n)) if unc.noise_dq_rad_s else np.zeros((n_steps, n))
    return nq, nd
