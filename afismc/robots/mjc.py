"""MuJoCo's C functions, for compiled (numba) callers: the plant's tick and the MuJoCo belief.

Written by hand because MuJoCo's Python bindings are Python functions, which compiled code cannot
call without the GIL; the shared library next to the ``mujoco`` package exports the same C API
(``mujoco/include/mujoco/mujoco.h``), called here through ctypes pointers, which numba calls
directly.  Pointers (``mjModel*``, ``mjData*``, ``mjtNum*``) pass as addresses (``size_t``).
"""

from __future__ import annotations

import ctypes
import glob
import os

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
