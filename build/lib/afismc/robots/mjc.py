"""MuJoCo's C functions, for compiled (numba) callers: the plant's tick and the MuJoCo belief.

Written by hand because MuJoCo's Python bindings are Python functions, which compiled code cannot
call without the GIL; the shared library next to the ``mujoco`` package exports the same C API
(``mujoco/include/mujoco/mujoco.h``), called here through ctypes pointers, which numba calls
directly.  Pointers (``mjModel*``, ``mjData*``, ``mjtNum*``) pass as addresses (``size_t``).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
import threading

import mujoco


def _library() -> ctypes.CDLL:
    here = os.path.dirname(mujoco.__file__)
    paths = sorted(glob.glob(os.path.join(here, "libmujoco.so*"))) + sorted(
        glob.glob(os.path.join(here, "libmujoco*.dylib")))
    for path in paths:
        try:
            return ctypes.CDLL(path)
        except OSError:
            continue
    raise ImportError(f"afismc.robots.mjc: MuJoCo's shared library is not next to the mujoco package "
                      f"({here}; looked for libmujoco.so*, libmujoco*.dylib)")


_LIB = _library()
_SZ = ctypes.c_size_t
_MD = ctypes.CFUNCTYPE(None, _SZ, _SZ)                       # f(const mjModel*, mjData*)


def _fn(name: str, proto=_MD):
    return proto(ctypes.cast(getattr(_LIB, name), ctypes.c_void_p).value)


mj_step = _fn("mj_step")
mj_kinematics = _fn("mj_kinematics")
mj_comPos = _fn("mj_comPos")
mj_makeM = _fn("mj_makeM")
mj_comVel = _fn("mj_comVel")
mj_passive = _fn("mj_passive")
#: mj_fullM(const mjModel* m, const mjData* d, mjtNum* dst): the dense mass matrix (MuJoCo >= 3.3)
mj_fullM = _fn("mj_fullM", ctypes.CFUNCTYPE(None, _SZ, _SZ, _SZ))
#: mj_rne(const mjModel* m, mjData* d, int flg_acc, mjtNum* result): C(q, dq) dq + g(q) with flg_acc = 0
mj_rne = _fn("mj_rne", ctypes.CFUNCTYPE(None, _SZ, _SZ, ctypes.c_int, _SZ))


# MuJoCo's Python bindings install a profiling timer as the global ``mjcb_time`` callback; MuJoCo
# then reads the clock around every stage of every step (measured here: 40 % of an RK4 mj_step of
# the planar arm, 5.2 vs 3.1 us).  afismc reads none of MuJoCo's profiler timers, so it switches
# the timer off while it steps its own plants, and puts back whatever was installed before (the
# bindings' timer or a user's own) when the last of its concurrent runs stops stepping: importing
# afismc changes no global callback of the caller's process, and a user's ``mjcb_control`` and the
# other callbacks are never touched.  ``mjcb_time`` is read and written as the C global it is
# (the bindings' ``get_mjcb_time`` does not report their own timer).
_MJCB_TIME = ctypes.c_void_p.in_dll(_LIB, "mjcb_time")
_profiler_lock = threading.Lock()
_profiler_depth = 0
_profiler_saved: int | None = None


@contextlib.contextmanager
def profiler_off():
    """MuJoCo's ``mjcb_time`` unset inside the block, restored after it (re-entrant, thread-safe:
    the first of overlapping blocks saves it, the last restores it).  Physics is unchanged."""
    global _profiler_depth, _profiler_saved
    with _profiler_lock:
        if _profiler_depth == 0:
            _profiler_saved = _MJCB_TIME.value
            _MJCB_TIME.value = None
        _profiler_depth += 1
    try:
        yield
    finally:
        with _profiler_lock:
            _profiler_depth -= 1
            if _profiler_depth == 0:
                _MJCB_TIME.value = _profiler_saved
                _profiler_saved = None


def profiler_callback() -> int | None:
    """The address of the ``mjcb_time`` MuJoCo calls now (None: no timer), for tests."""
    return _MJCB_TIME.value
