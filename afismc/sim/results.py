"""What runs give back: :class:`RunResult` (one run) and :class:`BatchResult` (many), one vocabulary.

Both name signals as :mod:`afismc.signals` does and metrics as :mod:`afismc.sim.metrics` does: a
recorded run's ``signals[name]`` is (N, ...), a batch's (B, N, ...); a run's ``metrics[name]`` is a
number (or a per-joint list), a batch's an array with the runs along the first axis.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from afismc.files import atomic
from afismc.signals import Q_DES_RAD, Q_RAD, TAU_CMD_NM, TIP_DES_M, TIP_M

if TYPE_CHECKING:                        # a type only: afismc.sim.case builds results, not the reverse
    from afismc.sim.case import CaseConfig
from afismc.sim import metrics, references


@dataclass
class RunResult:
    """One case's run: the config that made it, the time series and the metrics.

    Arrays have one row per control tick (``t_s``, s); joints along the last axis.
    """
    case: CaseConfig                         # the case that ran
    plant_info: dict                         # Plant.describe() of the plant that ran
    t_s: np.ndarray
    signals: dict[str, np.ndarray]           # name -> (n_ticks, ...); see afismc.signals
    metrics: dict = field(default_factory=dict)
    error: str | None = None                 # why the run failed (divergence), or None
    wall_s: float = 0.0
    files: dict = field(default_factory=lambda: {"mcap": None, "rrd": None, "plots": None, "data": None})

    @property
    def ok(self) -> bool:
        return self.error is None

    def e_rad(self) -> np.ndarray:
        """Tracking error e = q - q_d, rad, (n_ticks, n)."""
        return self.signals[Q_RAD] - self.signals[Q_DES_RAD]

    def write_npz(self, path: Path) -> Path:
        """Every recorded array (``t_s`` and each signal) as a compressed .npz, whole or absent:
        ``numpy.savez_compressed``'s format (``numpy.load`` reads it) at zlib level 1, written
        here because numpy has no level and its level 6 took 0.17 s against 0.08 s for a 10 s
        ramp case, to save 0.7 % of its 2.8 MB."""
        with atomic(path) as tmp:
            with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as z:
                for name, array in {"t_s": self.t_s, **self.signals}.items():
                    with z.open(f"{name}.npy", "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
        return path


@dataclass
class BatchResult:
    """Many runs: their cases, draws, metrics and (when recorded) signals, runs along axis 0."""
    cases: list                              # CaseConfig of each run
    link_scales: np.ndarray                  # (B, n_links) factor on each link's mass and inertia
    disturbance_amplitude_nm: np.ndarray     # (B, n) drawn amplitude of d(t) per joint, N m
    metrics: dict[str, np.ndarray]           # afismc.sim.metrics.ONLINE name -> (B,) or (B, n)
    ok: np.ndarray                           # (B,) bool
    failed_at_s: np.ndarray                  # (B,) time of the divergence, s (nan if none)
    errors: list                             # (B,) why each run failed, or None
    wall_s: float = 0.0
    steps: int = 0                           # ticks per run
    signals: dict[str, np.ndarray] | None = None   # name -> (B, N, ...) when recorded
    timings: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.cases)


def compute_metrics(result: RunResult, torque_limit_nm) -> dict:
    """A recorded run's metrics from its arrays (tracking, Cartesian, and a step's figures)."""
    sig = result.signals
    if len(result.t_s) == 0:
        return {}
    dt = result.case.control_period_s
    m = metrics.tracking_metrics(result.t_s, result.e_rad(), sig[TAU_CMD_NM], dt, torque_limit_nm)
    m.update(metrics.cartesian_metrics(sig[TIP_M], sig[TIP_DES_M]))
    ref = result.case.reference
    if isinstance(ref, references.StepRef):
        q0 = sig[Q_DES_RAD][0] if ref.step_time_s > 0 else sig[Q_RAD][0]
        m.update(metrics.step_metrics(result.t_s, sig[Q_RAD], q0, sig[Q_DES_RAD][-1], ref.step_time_s))
    return m
