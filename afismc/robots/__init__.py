"""Model beliefs: the analytic model a controller computes torques from.

A belief is never the plant.  Every belief offers, vectorised over leading axes (shape (..., n)):

* ``mass_matrix(q) -> (..., n, n)``  kg m^2
* ``coriolis(q, dq) -> (..., n)``     N m, c(q, dq) = C(q, dq) dq
* ``gravity(q) -> (..., n)``          N m
* ``bias(q, dq) -> (..., n)``         N m, N(q, dq) = c + g
* ``terms_into(q, dq, M, N)``          M(q) and N(q, dq) for (B, n) inputs into preallocated
  (B, n, n) and (B, n) arrays (compiled)
* ``gravity_into(q, g)``               g(q) into a preallocated (B, n) array (compiled)
* ``kernels()``                        the compiled functions behind the two, for compiled callers
  (:class:`BeliefKernels`)

Registered beliefs, by (model, name): see :data:`BELIEFS`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from afismc.errors import ConfigError
from afismc.robots.beliefs import BeliefKernels
from afismc.robots.planar3 import Planar3AsPrinted, Planar3Corrected, Planar3Params
from afismc.robots.puma560 import Puma560Belief, Puma560Params


class Belief(Protocol):
    name: str
    n_joints: int

    def mass_matrix(self, q: np.ndarray) -> np.ndarray: ...
    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray: ...
    def gravity(self, q: np.ndarray) -> np.ndarray: ...
    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray: ...
    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None: ...
    def gravity_into(self, q: np.ndarray, g: np.ndarray) -> None: ...
    def kernels(self) -> BeliefKernels: ...


BELIEFS = {
    ("planar3", "corrected"): lambda opts: Planar3Corrected(),
    ("planar3", "as_printed"): lambda opts: Planar3AsPrinted(),
    ("puma560", "nominal"): lambda opts: Puma560Belief("nominal", opts.weld, opts.weld_rad),
    ("puma560", "no_friction"): lambda opts: Puma560Belief("no_friction", opts.weld, opts.weld_rad),
    ("puma560", "rigid"): lambda opts: Puma560Belief("rigid", opts.weld, opts.weld_rad),
}


class _ModelOnly:
    """A model name standing for plant options with nothing welded."""

    def __init__(self, model: str):
        self.model, self.weld, self.weld_rad = model, (), ()


def make_belief(plant, name: str) -> Belief:
    """The belief ``name`` about a plant (its :class:`~afismc.sim.plant.PlantOptions`, or a model name
    for a model without variants that matter); an unknown pair lists the known ones."""
    opts = _ModelOnly(plant) if isinstance(plant, str) else plant
    try:
        make = BELIEFS[(opts.model, name)]
    except KeyError:
        known = ", ".join(f"{n!r}" for (m, n) in BELIEFS if m == opts.model) or "none"
        raise ConfigError(f"unknown belief {name!r} for model {opts.model!r}; known: {known}") from None
    return make(opts)


__all__ = ["Belief", "BeliefKernels", "BELIEFS", "make_belief", "Planar3Corrected", "Planar3AsPrinted", "Planar3Params",
           "Puma560Belief", "Puma560Params"]
