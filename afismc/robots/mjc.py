"""MuJoCo's C functions, for compiled (numba) callers: the plant's tick and the MuJoCo belief.

Written by hand because MuJoCo's Python bindings are Python functions, which compiled code cannot
call without the GIL; the shared library next to the ``mujoco`` package exports the same C API
(``mujoco/include/mujoco/mujoco.h``).  Each function is declared to numba by its symbol name
(:class:`numba.types.ExternalFunction`), after the library is loaded into LLVM's symbol table
(``llvmlite.binding.load_library_permanently``): compiled code then refers to the symbol, not to a
process's address, so the functions that call it can be cached by numba (``cache=True``) and load
in a fresh process without compiling (ctypes pointers are addresses of one process, and numba
refuses to cache a function holding one).  Pointers (``mjModel*``, ``mjData*``, ``mjtNum*``) pass
as pointer-sized integers (``intp``: the same registers as a pointer in the C calling convention).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import logging
import os
import threading

import llvmlite.binding as _llvm
import mujoco
from numba import types as _t


def _library_path() -> str:
    here = os.path.dirname(mujoco.__file__)
    paths = sorted(glob.glob(os.path.join(here, "libmujoco.so*"))) + sorted(
        glob.glob(os.path.join(here, "libmujoco*.dylib")))
    for path in paths:
        try:
            ctypes.CDLL(path)
            return path
        except OSError:
            continue
    raise ImportError(f"afismc.robots.mjc: MuJoCo's shared library is not next to the mujoco package "
                      f"({here}; looked for libmujoco.so*, libmujoco*.dylib)")


_PATH = _library_path()
_LIB = ctypes.CDLL(_PATH)
_llvm.load_library_permanently(_PATH)
_MD = _t.void(_t.intp, _t.intp)                               # f(const mjModel*, mjData*)

mj_step = _t.ExternalFunction("mj_step", _MD)
#: mj_step in two halves (not for RK4): mj_step1 up to the forces of the state (M in qM, qfrc_bias,
#: qfrc_passive, the poses), mj_step2 the actuation, constraints and integration
mj_step1 = _t.ExternalFunction("mj_step1", _MD)
mj_step2 = _t.ExternalFunction("mj_step2", _MD)
mj_kinematics = _t.ExternalFunction("mj_kinematics", _MD)
#: mj_step's own calls, in its order (engine_forward.c): mj_checkPos, mj_checkVel, mj_forward,
#: mj_checkAcc, then the integrator (mj_Euler, mj_RungeKutta(m, d, 4), mj_implicit); the tick makes
#: them one by one so that it can read the poses mj_forward computed (see afismc.sim.kernel)
mj_checkPos = _t.ExternalFunction("mj_checkPos", _MD)
mj_checkVel = _t.ExternalFunction("mj_checkVel", _MD)
mj_forward = _t.ExternalFunction("mj_forward", _MD)
mj_checkAcc = _t.ExternalFunction("mj_checkAcc", _MD)
mj_Euler = _t.ExternalFunction("mj_Euler", _MD)
mj_implicit = _t.ExternalFunction("mj_implicit", _MD)
mj_RungeKutta = _t.ExternalFunction("mj_RungeKutta", _t.void(_t.intp, _t.intp, _t.int32))
mj_comPos = _t.ExternalFunction("mj_comPos", _MD)
mj_makeM = _t.ExternalFunction("mj_makeM", _MD)
mj_comVel = _t.ExternalFunction("mj_comVel", _MD)
mj_passive = _t.ExternalFunction("mj_passive", _MD)
#: mj_fullM(const mjModel* m, const mjData* d, mjtNum* dst): the dense mass matrix (MuJoCo >= 3.3)
mj_fullM = _t.ExternalFunction("mj_fullM", _t.void(_t.intp, _t.intp, _t.intp))
#: the C library's memcpy(void* dst, const void* src, size_t bytes) (in every process: MuJoCo links it),
#: for copying MjData arrays one model computed into another's (afismc.robots.mujoco_belief)
memcpy = _t.ExternalFunction("memcpy", _t.voidptr(_t.intp, _t.intp, _t.intp))
#: mj_rne(const mjModel* m, mjData* d, int flg_acc, mjtNum* result): C(q, dq) dq + g(q) with flg_acc = 0
mj_rne = _t.ExternalFunction("mj_rne", _t.void(_t.intp, _t.intp, _t.int32, _t.intp))


# MuJoCo's global callbacks (``mjcb_time``, ``mjcb_control``, ``mjcb_passive``, ...) act on every
# model in the process.  The Python bindings install a profiling timer as ``mjcb_time``; MuJoCo then
# reads the clock around every stage of every step (measured here: 40 % of an RK4 mj_step of the
# planar arm, 5.2 vs 3.1 us), and a user's ``mjcb_control`` would add its torques to afismc's plant
# (and be called by the compiled tick without the GIL).  So afismc unsets them while it steps its own
# plants and puts back whatever was installed (the bindings' timer, a user's callbacks) when the last
# of its concurrent runs stops stepping: importing afismc changes no callback of the caller's process,
# and a user's ``mjcb_control`` fires on the user's own models as before.  They are read and written
# as the C globals they are (the bindings' ``get_mjcb_time`` does not report their own timer).
CALLBACKS = ("mjcb_time", "mjcb_control", "mjcb_passive", "mjcb_act_dyn", "mjcb_act_gain", "mjcb_act_bias",
             "mjcb_sensor", "mjcb_contactfilter")
_CALLBACK_VARS = {name: ctypes.c_void_p.in_dll(_LIB, name) for name in CALLBACKS}
_callbacks_lock = threading.Lock()
_callbacks_depth = 0
_callbacks_saved: dict[str, int | None] = {}
_warning_saved: list = []


def _mujoco_warning(text: str) -> None:
    """MuJoCo's warnings while afismc steps: to the ``afismc`` logger (the command line prints it
    on stderr), not MuJoCo's default, which appends them to ``MUJOCO_LOG.TXT`` in the working
    folder (a file the user never named) and prints them on stdout.  afismc reads the warnings it
    acts on from the model's own counters (a divergence names them)."""
    logging.getLogger("afismc").info("MuJoCo: %s", text)


@contextlib.contextmanager
def callbacks_off():
    """MuJoCo's global callbacks unset inside the block and restored after it (re-entrant and
    thread-safe: the first of overlapping blocks saves them, the last restores them); its warning
    handler is :func:`_mujoco_warning` meanwhile (no ``MUJOCO_LOG.TXT`` in the working folder)."""
    global _callbacks_depth
    with _callbacks_lock:
        if _callbacks_depth == 0:
            for name, var in _CALLBACK_VARS.items():
                _callbacks_saved[name] = var.value
                var.value = None
            _warning_saved[:] = [mujoco.get_mju_user_warning()]
            mujoco.set_mju_user_warning(_mujoco_warning)
        _callbacks_depth += 1
    try:
        yield
    finally:
        with _callbacks_lock:
            _callbacks_depth -= 1
            if _callbacks_depth == 0:
                for name, var in _CALLBACK_VARS.items():
                    var.value = _callbacks_saved.pop(name)
                mujoco.set_mju_user_warning(_warning_saved.pop())


def callback_addresses() -> dict[str, int | None]:
    """name -> the address of the callback MuJoCo calls now (None: none), for tests."""
    return {name: var.value for name, var in _CALLBACK_VARS.items()}
