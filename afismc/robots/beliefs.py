"""The compiled interface of a belief: what compiled code calls to get M0, N0 and g0."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class BeliefKernels(NamedTuple):
    """``terms(floats, ints, q, dq, M, N)`` writes M(q) (B, n, n) and N(q, dq) (B, n);
    ``gravity(floats, ints, q, g)`` writes g(q) (B, n); both compiled, rows of a batch."""
    terms: Any
    gravity: Any
    floats: np.ndarray
    ints: np.ndarray
