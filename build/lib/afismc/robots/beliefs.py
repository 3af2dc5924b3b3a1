"""What a belief is (:class:`Belief`, see :mod:`afismc.robots`) and its compiled interface
(:class:`BeliefKernels`): what compiled code calls to get M0, N0 and g0."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np


class BeliefKernels(NamedTuple):
    """``terms(floats, ints, q, dq, M, N)`` writes M(q) (B, n, n) and N(q, dq) (B, n);
    ``gravity(floats, ints, q, g)`` writes g(q) (B, n); both compiled, rows of a batch.
    ``floats`` is whatever the two read besides the state (an array, or a NamedTuple of arrays)."""
    terms: Any
    gravity: Any
    floats: Any
    ints: np.ndarray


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
