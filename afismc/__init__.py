"""afismc: integral sliding mode control (ISMC) and its adaptive fuzzy version (AFISMC) for robot
manipulators, on a MuJoCo plant, reproducing Yitbark (2019)."""

import os as _os

# The compiled kernels' thread pool.  OpenMP's threads spin for a while after each parallel
# region, which steals the cores from a batch's run threads in a Monte Carlo (measured: physics
# 1.6x slower); numba's own work-queue pool sleeps instead.  A NUMBA_THREADING_LAYER of the user's
# own overrides it.  Set in the environment, numba reads it when it is first imported (by the
# module that runs code), so importing afismc does not import numba (afismc --help starts fast),
# and processes started from here (Ray workers, tests) inherit it.
_os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")

__version__ = "0.1.0"
