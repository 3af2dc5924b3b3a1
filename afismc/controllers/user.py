"""A user's own law, without touching the package: loaded from a file, a module or an entry point.

``controller`` names a law in one of three ways (:func:`load`):

* ``"laws.py:Name"``: class ``Name`` of a Python file (a path relative to the experiment file);
* ``"package.module:Name"``: class ``Name`` of an importable module;
* a name in the entry-point group ``afismc.controllers`` of an installed package.

The class is either a :class:`~afismc.controllers.base.Controller` subclass (the compiled protocol:
its ``law`` a numba function, run in the compiled tick) or a plain class in numpy::

    class PDGravity:
        PARAMS = {"kp_nm_per_rad": 100.0, "kd_nm_s_per_rad": [20.0]}  # defaults: a number or a list
        TUNABLE = {"kp_nm_per_rad": "gain", "kd_nm_s_per_rad": (1.0, 100.0, "log")}
        SIGNALS = {"gravity_nm": "N m"}                                # recorded and plotted, with units
        def __init__(self, params: dict, context): ...   # context: belief, n_joints, dt_s, torque_limit_nm
        def reset(self, batch: int): ...
        def __call__(self, q, dq, q_d, dq_d, ddq_d): ...  # (B, n) arrays -> tau (B, n), N m
        # after a call, self.signals[name] is that tick's (B, n) array of each declared signal

which :class:`NumpyLaw` wraps as a Controller that runs through the Python tick (saturation, logs,
metrics, studies, claims and tuning all the same; a warning says once that it is not compiled).
Its parameters come from ``controller_params``, checked against ``PARAMS`` (an unknown key or a
non-number is an error naming the allowed keys); ``TUNABLE`` says what ``afismc tune`` searches:
``"gain"`` (log-uniform within start / spread .. start x spread, per joint when the start has one
value per joint), ``"order"`` (uniform 0.5 .. 1.5) or ``(low, high, "log" | "linear")``.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.metadata
import importlib.util
import re
import sys
import traceback
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from afismc.config import param
from afismc.controllers.base import Context, Controller
from afismc.errors import ConfigError

#: a SIGNALS name: an MCAP protobuf field and a Rerun entity path
SIGNAL_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
#: the entry-point group a package registers its laws in
ENTRY_POINT_GROUP = "afismc.controllers"
_LOADED: dict[str, type] = {}


class NotCompiledWarning(UserWarning):
    """A law that runs through the Python tick (correct, slower than the compiled one)."""


@dataclass(frozen=True)
class LawParams:
    """A numpy law's parameters: (name, value) pairs, a value a float or a tuple of floats (per joint)."""
    law: str = param(doc="the law, as named by the case's controller")
    values: tuple = param((), empty_ok=True, doc="(name, value) pairs, in the law's own units (its PARAMS)")

    def as_dict(self) -> dict:
        return {k: (np.array(v, dtype=float) if isinstance(v, tuple) else float(v)) for k, v in self.values}


def is_user_law(name: str) -> bool:
    """A controller named as a file or module (``...:Name``), not a registered name."""
    return ":" in name


def _load_file(path: Path, attr: str, spec: str) -> type:
    if not path.is_file():
        raise ConfigError(f"controller {spec!r}: no such file {path}")
    key = "afismc_user_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    module = sys.modules.get(key)
    if module is None:
        loader_spec = importlib.util.spec_from_file_location(key, path)
        if loader_spec is None or loader_spec.loader is None:
            raise ConfigError(f"controller {spec!r}: {path} cannot be imported as a Python module")
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[key] = module
        before = sys.dont_write_bytecode
        sys.dont_write_bytecode = True                # no __pycache__ beside the user's file
        try:
            loader_spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[key]
            raise ConfigError(f"controller {spec!r}: {path} fails when imported: {type(exc).__name__}: {exc}") from None
        finally:
            sys.dont_write_bytecode = before
    return _attribute(module, attr, spec)


def _attribute(module, attr: str, spec: str) -> type:
    cls = getattr(module, attr, None)
    if not isinstance(cls, type):
        names = sorted(n for n, v in vars(module).items() if isinstance(v, type) and not n.startswith("_"))
        raise ConfigError(f"controller {spec!r}: {module.__name__} has no class {attr!r}; its classes: "
                          + (", ".join(names) or "none"))
    return cls


def load(spec: str) -> type | None:
    """The class a user's ``controller`` names (see the module docstring), or None when ``spec``
    is neither ``...:Name`` nor an entry point."""
    if spec in _LOADED:
        return _LOADED[spec]
    if is_user_law(spec):
        target, _, attr = spec.rpartition(":")
        if not target or not attr.isidentifier():
            raise ConfigError(f"controller {spec!r}: allowed: 'file.py:Class' or 'package.module:Class'")
        if target.endswith(".py"):
            cls = _load_file(Path(target).expanduser().resolve(), attr, spec)
        else:
            try:
                module = importlib.import_module(target)
            except ImportError as exc:
                raise ConfigError(f"controller {spec!r}: cannot import module {target!r}: {exc}") from None
            cls = _attribute(module, attr, spec)
    else:
        points = [e for e in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP) if e.name == spec]
        if not points:
            return None
        try:
            cls = points[0].load()
        except Exception as exc:
            raise ConfigError(f"controller {spec!r} (entry point {points[0].value}): fails when loaded: "
                              f"{exc}") from None
    _LOADED[spec] = cls = checked_compiled(cls, spec) if issubclass(cls, Controller) else numpy_law(cls, spec)
    return cls


def failure(spec: str, where: str, exc: BaseException) -> ConfigError:
    """A user's law's failure (``where``: when it happened) as a ConfigError naming it: the
    exception's type and the first lines of its message (numba's typing errors are long)."""
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    text = " / ".join(lines[:4])
    text = text if len(text) <= 600 else text[:600] + " ..."
    return ConfigError(f"controller {spec}: {where}: {type(exc).__name__}: {text}")


def checked_compiled(cls: type[Controller], spec: str) -> type[Controller]:
    """A user's law to the compiled protocol, as it runs here: its ``law`` compiled again with
    numba's bounds checking (a write past an array's end is an IndexError, not memory corrupted
    or a crash: measured here, such a law otherwise ran "ok" with wrong torques, or segfaulted),
    and ``USER_SPEC`` naming it, by which the tick reports its errors as the law's
    (:func:`failure`).  The class itself is left as the user wrote it (a subclass)."""
    law = getattr(cls, "law", None)
    py = getattr(law, "py_func", None)
    attrs: dict[str, Any] = {"USER_SPEC": spec, "__module__": cls.__module__, "__doc__": cls.__doc__}
    if py is not None:
        import numba

        attrs["law"] = staticmethod(numba.njit(boundscheck=True, nogil=True)(py))
    return type(cls.__name__, (cls,), attrs)


def entry_point_names() -> list[str]:
    """The laws installed packages register (group ``afismc.controllers``)."""
    return sorted(_entry_points(tuple(sys.path)))


@functools.lru_cache(maxsize=8)
def _entry_points(path: tuple[str, ...]) -> dict[str, str]:
    """name -> ``module:attr`` of the group's entry points visible on ``path`` (sys.path: cached per
    value, so a study's thousands of cells scan the installed packages once)."""
    return {e.name: e.value for e in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def shadowed(builtin: set[str]) -> dict[str, str]:
    """The entry points named like a built-in law (never loaded: the built-in wins), name -> value."""
    return {k: v for k, v in _entry_points(tuple(sys.path)).items() if k in builtin}


def _tunable_ok(how) -> bool:
    if how in ("gain", "order"):
        return True
    if not (isinstance(how, (tuple, list)) and len(how) == 3 and how[2] in ("log", "linear")):
        return False
    lo, hi = how[0], how[1]
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in (lo, hi)):
        return False
    # within +-1e15: a range Optuna can sample (hi - lo finite, its log defined)
    return lo < hi and max(abs(lo), abs(hi)) <= 1e15 and (lo > 0 or how[2] == "linear")


def _declared(cls: type, spec: str) -> tuple[dict, dict, dict]:
    params = getattr(cls, "PARAMS", {})
    tunable = getattr(cls, "TUNABLE", {})
    signals = getattr(cls, "SIGNALS", {})
    for what, value in (("PARAMS", params), ("TUNABLE", tunable), ("SIGNALS", signals)):
        if not isinstance(value, Mapping):
            raise ConfigError(f"controller {spec!r}: {cls.__name__}.{what} must be a dict")
    for k, v in params.items():
        values = v if isinstance(v, (list, tuple)) else [v]
        if not values or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values):
            raise ConfigError(f"controller {spec!r}: {cls.__name__}.PARAMS[{k!r}] = {v!r}; allowed: a number or a "
                              "non-empty list of numbers")
    for k, how in tunable.items():
        if k not in params:
            raise ConfigError(f"controller {spec!r}: {cls.__name__}.TUNABLE names {k!r}, which is not in PARAMS")
        if not _tunable_ok(how):
            raise ConfigError(f"controller {spec!r}: {cls.__name__}.TUNABLE[{k!r}] = {how!r}; allowed: 'gain', "
                              "'order' or (low, high, 'log' | 'linear') with low < high, both within +-1e15 "
                              "(low > 0 for 'log')")
    if not all(isinstance(u, str) for u in signals.values()):
        raise ConfigError(f"controller {spec!r}: {cls.__name__}.SIGNALS maps each signal to its unit (a string)")
    for name in signals:
        # a field of the MCAP's protobuf message and a Rerun entity path: an identifier, nothing else
        if not (isinstance(name, str) and SIGNAL_NAME.fullmatch(name)):
            raise ConfigError(f"controller {spec!r}: {cls.__name__}.SIGNALS names {name!r}; allowed: letters, "
                              "digits and _, starting with a letter (it becomes an MCAP field and a Rerun path)")
    return dict(params), dict(tunable), dict(signals)


def numpy_law(cls: type, spec: str) -> type[Controller]:
    """The Controller that runs the plain numpy class ``cls`` (see the module docstring)."""
    params, tunable, signals = _declared(cls, spec)
    for method in ("reset", "__call__"):
        if not callable(getattr(cls, method, None)):
            raise ConfigError(f"controller {spec!r}: {cls.__name__} has no method {method}(); see "
                              "afismc.controllers.user")
    return type(f"NumpyLaw[{cls.__name__}]", (NumpyLaw,), {
        "name": spec, "user_class": cls, "PARAMS": params, "TUNABLE": tunable,
        "SIGNAL_UNITS": dict(signals)})


def law_params(cls: Any, data: Mapping | None, where: str) -> LawParams:
    """A numpy law's :class:`LawParams` from ``controller_params`` (checked against its PARAMS)."""
    data = dict(data or {})
    if set(data) == {"law", "values"} and not set(data) & set(cls.PARAMS) and data["law"] == cls.name:
        data = {k: v for k, v in data["values"]}    # its own recorded form (a study's plan, to_dict)
    unknown = sorted(set(data) - set(cls.PARAMS))
    if unknown:
        raise ConfigError(f"{where}: unknown key 'controller_params.{unknown[0]}' for {cls.name}; allowed keys here: "
                          + (", ".join(sorted(cls.PARAMS)) or "none (its PARAMS is empty)"))
    values = []
    for k, default in cls.PARAMS.items():
        v = data.get(k, default)
        many = isinstance(v, (list, tuple))
        items = list(v) if many else [v]
        if not items or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)
                                for x in items):
            raise ConfigError(f"{where}: key 'controller_params.{k}' = {v!r}; allowed: a finite number or a list "
                              "of them")
        values.append((k, tuple(float(x) for x in items) if many else float(v)))
    return LawParams(cls.name, tuple(values))


class NumpyLaw(Controller):
    """A user's numpy class run as a Controller through the Python tick (:func:`numpy_law` makes one
    subclass per user class)."""

    user_class: type
    PARAMS: dict = {}
    Config = LawParams
    MODEL = "none"
    law = None

    def __init__(self, config: LawParams, context: Context):
        warnings.warn(f"controller {self.name}: a numpy law, not compiled; it runs through the Python tick",
                      NotCompiledWarning, stacklevel=2)
        self.user: Any = None
        super().__init__(config, context)

    def _new_user(self) -> Any:
        try:
            return self.user_class(self.config.as_dict(), self.ctx)
        except Exception as exc:
            raise ConfigError(f"controller {self.name}: {self.user_class.__name__}(params, context) failed: "
                              f"{type(exc).__name__}: {exc}") from None

    @staticmethod
    def params(config, context):
        return ()

    def reset(self, batch: int = 1) -> None:
        """A new run: a fresh instance of the user's class, then its ``reset`` (state a law sets in
        ``__init__`` cannot leak from one run of a study into the next, so results do not depend
        on which worker thread ran which runs)."""
        super().reset(batch)
        self.user = self._new_user()
        self.user.reset(int(batch))

    def compiled(self):
        raise TypeError(f"controller {self.name} is a numpy law: it has no compiled form")

    def __call__(self, q, dq, q_d, dq_d, ddq_d) -> np.ndarray:
        """Torque (B, n), N m: the user's law, saturated; its declared signals copied out.  A law that
        fails (any exception, ``sys.exit`` and ``KeyboardInterrupt`` included), returns the wrong
        shape, complex numbers, or a torque that is not finite, is a ConfigError naming it, the tick
        and its own line (exit 2)."""
        try:
            raw = np.asarray(self.user(q, dq, q_d, dq_d, ddq_d))
        except (Exception, SystemExit, KeyboardInterrupt, GeneratorExit) as exc:
            # a law's sys.exit() or its own KeyboardInterrupt is the law's failure, not afismc's exit
            frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename != __file__]
            at = f" ({frames[-1].filename}:{frames[-1].lineno})" if frames else ""
            raise failure(self.name, f"its __call__ failed at tick {self.ticks}{at}", exc) from None
        shape = (self.batch, self.n)
        if raw.shape != shape:
            raise ConfigError(f"controller {self.name}: returned torques of shape {raw.shape}; allowed: {shape} "
                              "(B, n)")
        if not np.isrealobj(raw) or raw.dtype.kind not in "fiub":
            raise ConfigError(f"controller {self.name}: returned torques of dtype {raw.dtype} at tick {self.ticks}; "
                              "allowed: real numbers (N m)")
        tau = raw.astype(np.float64)
        if not np.isfinite(tau).all():
            bad = np.argwhere(~np.isfinite(tau))[0]
            raise ConfigError(f"controller {self.name}: returned a torque of {float(tau[tuple(bad)])!r} N m (joint "
                              f"{int(bad[-1]) + 1}) at tick {self.ticks}; allowed: finite numbers (the motors "
                              "saturate a large one, not an infinite one)")
        self.out[0] = tau
        own = getattr(self.user, "signals", {})
        for i, name in enumerate(self.SIGNALS):
            if name not in own:
                raise ConfigError(f"controller {self.name}: declares signal {name!r} in SIGNALS but did not set "
                                  f"self.signals[{name!r}] in __call__")
            value = np.asarray(own[name])
            if value.shape not in (shape, (self.n,), ()) or not np.isrealobj(value) or value.dtype.kind not in "fiub":
                raise ConfigError(f"controller {self.name}: self.signals[{name!r}] at tick {self.ticks} is "
                                  f"{value.dtype} of shape {value.shape}; allowed: real numbers of shape {shape} "
                                  f"(B, n), ({self.n},) or a scalar")
            self.out[1 + i] = value
        return self.tick_done(tau)

    law_numpy = __call__
