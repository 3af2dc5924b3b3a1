"""afismc: integral sliding mode control (ISMC) and its adaptive fuzzy version (AFISMC) for robot
manipulators, on a MuJoCo plant, reproducing Yitbark (2019)."""

__version__ = "0.1.0"
