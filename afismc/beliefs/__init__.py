"""Model beliefs: the analytic model a controller computes torques from.

A belief is never the plant.  Every belief offers, vectorised over leading axes (shape (..., n)):

* ``mass_matrix(q) -> (..., n, n)``  kg m^2
* ``coriolis(q, dq) -> (..., n)``     N m, c(q, dq) = C(q, dq) dq
* ``gravity(q) -> (..., n)``          N m
* ``bias(q, dq) -> (..., n)``         N m, N(q, dq) = c + g
* ``terms_into(q, dq, M, N)``          M(q) and N(q, dq) for (B, n) inputs into preallocated
  (B, n, n) and (B, n) arrays: the hot path of model-based controllers (compiled where it matters)

Registered beliefs, by (model, name): see :data:`BELIEFS`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..config import ConfigError
from .planar3 import Planar3AsPrinted, Planar3Corrected, Planar3Params


class Belief(Protocol):
    name: str
    n_joints: int

    def mass_matrix(self, q: np.ndarray) -> np.ndarray: ...
    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray: ...
    def gravity(self, q: np.ndarray) -> np.ndarray: ...
    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray: ...
    def terms_into(self, q: np.ndarray, dq: np.ndarray, M: np.ndarray, N: np.ndarray) -> None: ...


BELIEFS = {
    ("planar3", "corrected"): Planar3Corrected,
    ("planar3", "as_printed"): Planar3AsPrinted,
}


def make_belief(model: str, name: str) -> Belief:
    """The belief ``name`` about plant model ``model``; an unknown pair lists the known ones."""
    try:
        cls = BELIEFS[(model, name)]
    except KeyError:
        known = ", ".join(f"{n!r}" for (m, n) in BELIEFS if m == model) or "none"
        raise ConfigError(f"unknown belief {name!r} for model {model!r}; known: {known}") from None
    return cls()


__all__ = ["Belief", "BELIEFS", "make_belief", "Planar3Corrected", "Planar3AsPrinted", "Planar3Params"]
