"""afismc: integral sliding mode control (ISMC) and its adaptive fuzzy version (AFISMC) for robot
manipulators, on a MuJoCo plant, reproducing Yitbark (2019).

Importing afismc changes nothing in the caller's process: no environment variable, no matplotlib
backend, no MuJoCo callback (:mod:`afismc.robots.mjc`), and numba only by adding afismc's own cache
locator ahead of numba's (:mod:`afismc.jit`) when a kernel module is first imported.
"""

__version__ = "0.1.0"
