"""afismc: integral sliding mode control (ISMC) and its adaptive fuzzy version (AFISMC) for robot
manipulators, on a MuJoCo plant, reproducing Yitbark (2019)."""

import os as _os

# The compiled kernels' thread pool.  OpenMP's threads spin for a while after each parallel
# region, which steals the cores from mujoco.batch's threads in a Monte Carlo (measured: physics
# 1.6x slower); numba's own work-queue pool sleeps instead.  NUMBA_THREADING_LAYER overrides.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    import numba as _numba

    _numba.config.THREADING_LAYER = "workqueue"

__version__ = "0.1.0"
