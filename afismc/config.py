"""Strict construction of frozen dataclass configs from plain mappings (TOML tables).

Frozen dataclasses are the single source of defaults.  Experiment files only override them, and
:func:`build` rejects, with the file, the dotted key and what is allowed:

* unknown keys,
* values of the wrong type,
* values outside a field's range or choices.

A field declares its range with :func:`param`::

    @dataclass(frozen=True)
    class Gains:
        kp_per_s: tuple[float, ...] = param((20.0,), gt=0.0, doc="...")

Sequences become tuples (hashable, immutable).  A field typed ``tuple[float, ...]`` also accepts
a single number, stored as a 1-tuple; the code that knows the joint count broadcasts it with
:func:`per_joint`.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol, Union, get_args, get_origin

import numpy as np

from afismc.errors import ConfigError


def param(default: Any = dataclasses.MISSING, *, ge: float | None = None, gt: float | None = None,
          le: float | None = None, lt: float | None = None, doc: str = "", empty_ok: bool = False) -> Any:
    """A dataclass field with an optional numeric range (applied to every element of a tuple);
    ``empty_ok`` lets a tuple field be an empty list."""
    meta = {"ge": ge, "gt": gt, "le": le, "lt": lt, "doc": doc, "empty_ok": empty_ok}
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not allowed; use a tuple")
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    parts = []
    for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(key) is not None:
            parts.append(f"{sym} {meta[key]}")
    return " and ".join(parts)


#: every integer a config takes is below this (numpy, seeds and MuJoCo take 64-bit integers)
INT_LIMIT = 2**63


def _check_range(value: float, meta: Mapping[str, Any], where: str, key: str) -> None:
    if isinstance(value, int) and abs(value) >= INT_LIMIT:
        raise ConfigError(f"{where}: key '{key}' = {_short(value)} is out of range; allowed: an integer "
                          f"below 2^63" + (f", {_range_text(meta)}" if _range_text(meta) else ""))
    ok = True
    if meta.get("gt") is not None and not value > meta["gt"]:
        ok = False
    if meta.get("ge") is not None and not value >= meta["ge"]:
        ok = False
    if meta.get("lt") is not None and not value < meta["lt"]:
        ok = False
    if meta.get("le") is not None and not value <= meta["le"]:
        ok = False
    if not np.isfinite(value):
        ok = False
    if not ok:
        raise ConfigError(f"{where}: key '{key}' = {_short(value)} is out of range; allowed: "
                          f"{_range_text(meta) or 'a finite number'}")


class ConfigDataclass(Protocol):
    """Any frozen config dataclass instance (a controller's ``Config``, a numpy law's parameters):
    the type of a field that holds a config built elsewhere, checked by :func:`convert` to be one."""
    __dataclass_fields__: ClassVar[dict[str, Any]]


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _type_name(tp: Any) -> str:
    if get_origin(tp) is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if get_origin(tp) is tuple:
        args = get_args(tp)
        inner = _type_name(args[0]) if args else "values"
        plural = {"a number": "numbers", "an integer": "integers", "a string": "strings"}.get(inner, inner)
        return f"a list of {plural} (or a single one)" if args and args[-1] is Ellipsis else "a list"
    if _is_dataclass_type(tp):
        return f"a table ({tp.__name__})"
    if get_origin(tp) in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if get_origin(tp) is dict:
        return f"a table of {_type_name(get_args(tp)[1])}"
    if tp is ConfigDataclass:
        return "a config table"
    return getattr(tp, "__name__", str(tp))


def convert(value: Any, tp: Any, meta: Mapping[str, Any], where: str, key: str) -> Any:
    """Convert ``value`` to type ``tp`` or raise :class:`ConfigError` naming ``where`` and ``key``."""
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return convert(value, arg, meta, where, key)
            except ConfigError:
                pass
        raise ConfigError(f"{where}: key '{key}' = {value!r} has the wrong type; allowed: "
                          f"{_type_name(tp)}")
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices or type(value) is not type(choices[0]):
            raise ConfigError(f"{where}: key '{key}' = {value!r} is not allowed; allowed: "
                              + ", ".join(repr(c) for c in choices))
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: key '{key}' = {value!r} must be true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{where}: key '{key}' = {_short(value)} must be an integer")
        _check_range(int(value), meta, where, key)
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{where}: key '{key}' = {_short(value)} must be a number")
        try:
            number = float(value)
        except OverflowError:
            raise ConfigError(f"{where}: key '{key}' = {_short(value)} is out of range; allowed: "
                              f"{_range_text(meta) or 'a finite number'}") from None
        _check_range(number, meta, where, key)
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: key '{key}' = {value!r} must be a string")
        return value
    if origin is tuple:
        args = get_args(tp)
        variadic = len(args) == 2 and args[1] is Ellipsis
        if variadic and not isinstance(value, (list, tuple)):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: key '{key}' = {value!r} must be {_type_name(tp)}")
        if variadic:
            if len(value) == 0 and not meta.get("empty_ok"):
                raise ConfigError(f"{where}: key '{key}' must not be an empty list")
            return tuple(convert(v, args[0], meta, where, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: key '{key}' must have {len(args)} elements, got {len(value)}")
        return tuple(convert(v, a, meta, where, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is dict:
        key_type, value_type = get_args(tp)
        if not isinstance(value, Mapping) or not all(isinstance(k, key_type) for k in value):
            raise ConfigError(f"{where}: key '{key}' must be {_type_name(tp)}")
        return {k: convert(v, value_type, meta, where, f"{key}.{k}") for k, v in value.items()}
    if tp is ConfigDataclass:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return value
        raise ConfigError(f"{where}: key '{key}' must be a built config (a frozen dataclass), got "
                          f"{type(value).__name__}")
    if _is_dataclass_type(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: key '{key}' must be a table ({tp.__name__})")
        return build(tp, value, where=where, prefix=f"{key}.")
    if tp is Any:
        return value
    raise TypeError(f"unsupported config type {tp!r} for key {key}")


def build(cls: type, data: Mapping[str, Any] | None, *, where: str, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from ``data``, strictly.  ``where`` names the source (a file)."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key '{prefix}{unknown[0]}'; allowed keys here: "
                          + ", ".join(sorted(known)))
    kwargs = {}
    for name, f in known.items():
        if name in data:
            kwargs[name] = convert(data[name], hints[name], f.metadata, where, prefix + name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key '{prefix}{name}' ({_type_name(hints[name])})")
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {prefix.rstrip('.') or cls.__name__}: {exc}") from None


def to_dict(obj: Any) -> Any:
    """A config as plain data (tuples as lists), ready for JSON or TOML; inverse of :func:`build`."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def law_label(name: str) -> str:
    """How a law is shown (tables, legends, titles): a law in a file as ``file.py:Class``, its
    folder left out (the full path stays in the summary and the study's manifest); any other name
    as it is."""
    if ".py:" in name:
        file, _, cls = name.rpartition(":")
        return f"{Path(file).name}:{cls}"
    return name


def per_joint(values: tuple[float, ...], n: int, what: str) -> np.ndarray:
    """Broadcast a 1-tuple to ``n`` joints, or check that the tuple has ``n`` elements."""
    arr = np.asarray(values, dtype=float)
    if arr.shape == (1,):
        return np.full(n, arr[0])
    if arr.shape != (n,):
        raise ConfigError(f"'{what}' must have 1 or {n} elements (one per joint), got {arr.size}")
    return arr.copy()



def describe(cls: type, prefix: str = "") -> list[dict]:
    """Every field of config ``cls`` (nested tables flattened to dotted keys): key, allowed type,
    default, range and doc, for ``afismc list --params`` and generated references."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else "(required)"
        if _is_dataclass_type(tp) and default != "(required)":
            rows += describe(tp, prefix=f"{prefix}{f.name}.")
            continue
        rows.append({"key": prefix + f.name, "type": _type_name(tp), "default": to_dict(default),
                     "range": _range_text(f.metadata), "doc": f.metadata.get("doc", "")})
    return rows


#: what bad input can make the libraries below raise (MuJoCo, numpy, float arithmetic, recursion)
_BAD_INPUT = (ValueError, TypeError, OverflowError, ZeroDivisionError, FloatingPointError, ArithmeticError,
              IndexError, KeyError, RecursionError, MemoryError)


def checked(where: str, build_it, *args):
    """``build_it(*args)``, with any error bad input can cause turned into a ConfigError naming ``where``."""
    try:
        return build_it(*args)
    except ConfigError as exc:
        if str(exc).startswith(where.split(":")[0]):
            raise
        raise ConfigError(f"{where}: {exc}") from None
    except _BAD_INPUT as exc:
        raise ConfigError(f"{where}: cannot be built as written ({type(exc).__name__}: {exc}); check its "
                          "values against afismc list --params") from None


def table_of(data: dict, key: str, where: str):
    """``data[key]`` if it is a table, None if absent; anything else is an error naming the key."""
    value = data.get(key)
    if value is not None and not isinstance(value, dict):
        raise ConfigError(f"{where}: key '{key}' must be a table")
    return value
