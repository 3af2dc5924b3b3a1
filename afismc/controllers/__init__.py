"""Controller registry: one law per module, registered by name; a user's own law by its file,
module or entry point (:mod:`afismc.controllers.user`).

>>> make_controller("ismc", {"gamma_nm": 10.0}, context)      # doctest: +SKIP
>>> make_controller("/home/me/laws.py:PDGravity", {"kp_nm_per_rad": 50.0}, context)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Mapping

from afismc.config import build
from afismc.controllers import user
from afismc.controllers.afismc import AFISMC, AFISMCConfig
from afismc.controllers.base import Context, Controller
from afismc.controllers.ctc import CTC, CTCConfig
from afismc.controllers.fopid import FOPID, FOPIDConfig
from afismc.controllers.fuzzy_pid import FOFuzzyPID, FOFuzzyPIDConfig, FuzzyPID, FuzzyPIDConfig
from afismc.controllers.ismc import ISMC, ISMCConfig
from afismc.controllers.pid import PID, PIDConfig
from afismc.controllers.smc import SMC, SMCConfig
from afismc.errors import ConfigError

REGISTRY: dict[str, type[Controller]] = {c.name: c for c in (PID, CTC, SMC, ISMC, AFISMC, FOPID, FuzzyPID,
                                                             FOFuzzyPID)}


def controller_class(name: str) -> type[Controller]:
    """The law ``name``: registered, ``file.py:Class``, ``package.module:Class`` or an entry point."""
    clash = user.shadowed(set(REGISTRY))
    if clash:
        k, v = next(iter(sorted(clash.items())))
        raise ConfigError(f"the entry point {k!r} (group {user.ENTRY_POINT_GROUP}, {v}) has the name of the "
                          f"built-in law {k!r}, which would hide it; allowed: another name for the entry point")
    if name in REGISTRY:
        return REGISTRY[name]
    cls = user.load(name)
    if cls is None:
        extra = user.entry_point_names()
        raise ConfigError(f"unknown controller {name!r}; known: {', '.join(sorted(REGISTRY) + extra)}, or your own "
                          "law as 'laws.py:Class' or 'package.module:Class'")
    return cls


def controller_config(name: str, params: Mapping | None, where: str = "controller_params"):
    """The frozen config of controller ``name`` from a mapping (unknown keys are errors)."""
    cls = controller_class(name)
    if issubclass(cls, user.NumpyLaw):
        return user.law_params(cls, params, where)
    return build(cls.Config, params or {}, where=where, prefix="controller_params.")


def make_controller(name: str, params, context: Context) -> Controller:
    """Build controller ``name`` from its config (or a mapping of overrides) and a context."""
    cls = controller_class(name)
    config = params if isinstance(params, cls.Config) else controller_config(name, params)
    return cls(config, context)


__all__ = ["REGISTRY", "Context", "Controller", "make_controller", "controller_config", "controller_class",
           "PIDConfig", "CTCConfig", "SMCConfig", "ISMCConfig", "AFISMCConfig", "FOPIDConfig",
           "FuzzyPIDConfig", "FOFuzzyPIDConfig"]
