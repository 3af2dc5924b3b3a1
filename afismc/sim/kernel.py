"""The control tick, compiled: measure, belief, law, saturate, actuate, record, step.

:func:`run_ticks` advances one simulation by ticks k0..k1 in one compiled call (numba, the GIL
released; :func:`tick_for` gives it with the law and the belief compiled in, cached on disk),
calling MuJoCo's C ``mj_kinematics`` and ``mj_step`` on the plant's own ``MjModel``/``MjData``
(:class:`afismc.sim.plant.PlantView`).  One tick k:

1. measure: q, dq of the plant's joints (recorded), plus the drawn encoder noise (what the
   controller sees);
2. belief: M0, N0 or g0 at the measured state, if the controller's law reads them (where the
   belief is the plant's own model and the controller sees the true state, read from the plant's
   ``mj_step1``: :data:`MODEL_PLANT_STEP1`);
3. law: the controller's compiled law, one row (:mod:`afismc.controllers.base`);
4. saturate to the motor limits, actuate: the motors deliver ``input_gain`` x the command; the
   external disturbance d(t_k) acts at the joints;
5. record (when recording): the state, torques, tool point, body poses and the controller's
   signals; accumulate the online metrics (:func:`afismc.sim.metrics.accumulate`) unless the
   run computes them from its record.  The poses are those the first physics step computes at
   this state: the tick makes that step in ``mj_step``'s own calls and reads them after its
   ``mj_forward`` (:func:`afismc.sim.plant.step_mode`; else after an ``mj_kinematics`` of their
   own, which cost the planar arm 0.2 us a tick);
6. step: ``n_substeps`` physics steps; a MuJoCo warning or a joint faster than the plant's bound
   ends the call early so that :meth:`afismc.sim.plant.Plant.check` can diagnose it.

Every run (a single case, each run of a study) goes through this function; the Python loop in
:mod:`afismc.sim.simulate` is the oracle the tests hold it to, bit for bit.

ISMC/AFISMC's law and the beliefs' kernels are declared ``inline="always"``, so numba compiles them
into the tick: a call passes its parameter tuples field by field, and that cost grew with every
field (measured on the planar arm: one more 2-D array in ISMC's parameters made its tick 0.6 us
slower; inlining the law made AFISMC's 0.4 us faster, the UR5e's about 1 us).  The other built-in
laws stay calls: inlining makes every tick that uses a law compile it again, and no bench figure
rests on them.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import threading
from typing import NamedTuple

import numpy as np

from afismc import jit
from afismc.jit import cache_root, compiled_source, numba
from afismc.robots.mjc import mj_checkAcc as _mj_checkAcc
from afismc.robots.mjc import mj_checkPos as _mj_checkPos
from afismc.robots.mjc import mj_checkVel as _mj_checkVel
from afismc.robots.mjc import mj_Euler as _mj_Euler
from afismc.robots.mjc import mj_forward as _mj_forward
from afismc.robots.mjc import mj_implicit as _mj_implicit
from afismc.robots.mjc import mj_kinematics as _mj_kinematics
from afismc.robots.mjc import mj_RungeKutta as _mj_RungeKutta
from afismc.robots.mjc import mj_step as _mj_step
from afismc.robots.mjc import mj_step2 as _mj_step2
from afismc.sim.metrics import accumulate
from afismc.sim.plant import STEP_EULER, STEP_RK4, STEP_WHOLE

#: which belief terms a law reads (Controller.MODEL) as the tick's flag
MODEL_FLAGS = {"none": 0, "gravity": 1, "full": 2}
#: the tick's flag for a law reading M0 and N0 of the plant's own model at its own state
#: (:meth:`afismc.robots.mujoco_belief.MujocoBelief.fused_kernels`): the belief's ``terms`` runs the
#: plant's ``mj_step1`` (which also computes the poses), and the tick's first physics step is its
#: ``mj_step2``
MODEL_PLANT_STEP1 = 3


class CaseInputs(NamedTuple):
    """What a run feeds the tick besides the plant and the law (tick-indexed arrays are (N, ...))."""
    q_des_rad: np.ndarray
    dq_des_rad_s: np.ndarray
    ddq_des_rad_s2: np.ndarray
    tip_des_m: np.ndarray                 # (N, 3)
    noise_q_rad: np.ndarray               # (N, n), or (0, n): no angle noise
    noise_dq_rad_s: np.ndarray            # (N, n), or (0, n)
    disturbance_amplitude_nm: np.ndarray  # (n,)
    disturbance_wave: np.ndarray          # (N,): d(t_k) = amplitude x wave[k]
    input_gain: float                     # delivered / commanded torque, 1
    torque_limit_nm: np.ndarray           # (n,)
    dt_s: float                           # control tick, s


class Recording(NamedTuple):
    """The arrays a recorded run fills, one row per tick (all with 0 rows: nothing recorded)."""
    q_rad: np.ndarray                     # (N, n)
    dq_rad_s: np.ndarray
    tau_cmd_nm: np.ndarray
    tau_applied_nm: np.ndarray
    tip_m: np.ndarray                     # (N, 3)
    body_pos_m: np.ndarray                # (N, nb, 3)
    body_quat_wxyz: np.ndarray            # (N, nb, 4)
    ctrl: np.ndarray                      # (n_signals, N, n)


def no_recording(n_joints: int, n_bodies: int, n_signals: int) -> Recording:
    """A :class:`Recording` of zero rows (a study's runs keep only their metric sums)."""
    z = np.zeros
    return Recording(z((0, n_joints)), z((0, n_joints)), z((0, n_joints)), z((0, n_joints)), z((0, 3)),
                     z((0, n_bodies, 3)), z((0, n_bodies, 4)), z((n_signals, 0, n_joints)))


@numba.njit(cache=True, nogil=True)
def actuate_step(lp, ls, step, substeps):
    """The motors' output over physics step ``step`` of the run (afismc.sim.realism): the command
    issued ``lp.delay_steps`` physics steps ago (zero before the first), slew-limited, lagged;
    written to ``ls.motor``."""
    m = (step - lp.delay_steps) // substeps               # the tick whose command arrives now
    for i in range(ls.motor.shape[0]):
        u = ls.ring[m % ls.ring.shape[0], i] if m >= 0 else 0.0
        if lp.rate_step_nm < np.inf:
            lo, hi = ls.work[i] - lp.rate_step_nm, ls.work[i] + lp.rate_step_nm
            u = lo if u < lo else (hi if u > hi else u)
        ls.work[i] = u
        ls.motor[i] = ls.motor[i] + lp.lag_beta * (u - ls.motor[i]) if lp.lag_beta > 0.0 else u


@compiled_source
def _ticks(k0, k1, pv, warning_count, inp, rec, sums, law, params, state, out, model,
           terms, gravity, belief_floats, belief_ints, lp, ls):
    """Ticks k0..k1 of one simulation (see the module docstring).

    Returns (ticks done, check): ``check`` is True when the last tick left a MuJoCo warning or a
    joint speed beyond the bound, for :meth:`Plant.check` to diagnose.
    """
    n = inp.q_des_rad.shape[1]
    nb = rec.body_pos_m.shape[1]
    n_sig = out.shape[0] - 1
    record = rec.q_rad.shape[0] > 0
    online = sums.joint.shape[1] > 0                          # metric sums of no joint: none kept
    noisy_q = inp.noise_q_rad.shape[0] > 0
    noisy_dq = inp.noise_dq_rad_s.shape[0] > 0
    M0 = np.zeros((1, n, n))
    N0 = np.zeros((1, n))
    g0 = np.zeros((1, n))
    qm = np.empty((1, n))
    dqm = np.empty((1, n))
    q_true = np.empty(n)
    tau_cmd = np.empty(n)
    tip = np.empty(3)
    for k in range(k0, k1):
        for i in range(n):                                   # 1. measure
            q = pv.qpos[pv.q_address[i]]
            dq = pv.qvel[pv.dq_address[i]]
            q_true[i] = q
            if record:
                rec.q_rad[k, i] = q
                rec.dq_rad_s[k, i] = dq
            qn = q + inp.noise_q_rad[k, i] if noisy_q else q
            if lp.q_resolution_rad > 0.0:                    # the encoder's count (afismc.sim.realism)
                qn = lp.q_resolution_rad * np.floor(qn / lp.q_resolution_rad + 0.5)
            qm[0, i] = qn
            if lp.velocity_mode == 0:
                dqm[0, i] = dq + inp.noise_dq_rad_s[k, i] if noisy_dq else dq
            else:                                            # estimated from the measured angles
                v = 0.0 if k == 0 else (qn - ls.q_prev[i]) / inp.dt_s
                ls.q_prev[i] = qn
                if lp.velocity_mode == 2:
                    ls.v_filt[i] = ls.v_filt[i] + lp.velocity_alpha * (v - ls.v_filt[i])
                    v = ls.v_filt[i]
                dqm[0, i] = v
        if model == 2 or model == MODEL_PLANT_STEP1:         # 2. belief (or the plant's mj_step1)
            terms(belief_floats, belief_ints, qm, dqm, M0, N0)
        elif model == 1:
            gravity(belief_floats, belief_ints, qm, g0)
        law(0, 1, k, qm, dqm, inp.q_des_rad[k:k + 1], inp.dq_des_rad_s[k:k + 1],   # 3. law
            inp.ddq_des_rad_s2[k:k + 1], M0, N0, g0, params, state, out)
        for i in range(n):                                   # 4. saturate, actuate
            tau = out[0, 0, i]
            lim = inp.torque_limit_nm[i]
            if tau > lim:
                tau = lim
            if tau < -lim:
                tau = -lim
            applied = tau * inp.input_gain
            tau_cmd[i] = tau
            pv.qfrc_applied[pv.dq_address[i]] = inp.disturbance_amplitude_nm[i] * inp.disturbance_wave[k]
            if lp.plain:
                pv.ctrl[pv.actuator[i]] = applied
            else:                                            # issued now, acts later (actuate_step)
                ls.ring[k % ls.ring.shape[0], i] = applied
            if record:
                rec.tau_cmd_nm[k, i] = tau
                if lp.plain:
                    rec.tau_applied_nm[k, i] = applied
        if not lp.plain:                                     # the motors' output over the first step
            actuate_step(lp, ls, k * pv.n_substeps, pv.n_substeps)
            for i in range(n):
                pv.ctrl[pv.actuator[i]] = ls.motor[i]
                if record:
                    rec.tau_applied_nm[k, i] = ls.motor[i]
        if model == MODEL_PLANT_STEP1:                       # the poses of this state: mj_step1's
            pass
        elif pv.step_mode == STEP_WHOLE:
            _mj_kinematics(pv.model_address, pv.data_address)
        else:                                                # the first step's own, as mj_step makes them
            _mj_checkPos(pv.model_address, pv.data_address)
            _mj_checkVel(pv.model_address, pv.data_address)
            _mj_forward(pv.model_address, pv.data_address)
        for j in range(3):                                   # 5. record the poses of this state
            tip[j] = pv.site_xpos[pv.site, j] if pv.site >= 0 else np.nan   # no tool site: no tool point
        if record:
            for j in range(3):
                rec.tip_m[k, j] = tip[j]
            for b in range(nb):
                for j in range(3):
                    rec.body_pos_m[k, b, j] = pv.xpos[b + 1, j]
                for j in range(4):
                    rec.body_quat_wxyz[k, b, j] = pv.xquat[b + 1, j]
            for s in range(n_sig):
                for i in range(n):
                    rec.ctrl[s, k, i] = out[1 + s, 0, i]
        if online:
            accumulate(sums, k * inp.dt_s, q_true, inp.q_des_rad[k], tau_cmd, tip, inp.tip_des_m[k],
                       inp.torque_limit_nm)
        for j in range(pv.n_substeps):                       # 6. step
            if j > 0 and not lp.plain:
                actuate_step(lp, ls, k * pv.n_substeps + j, pv.n_substeps)
                for i in range(n):
                    pv.ctrl[pv.actuator[i]] = ls.motor[i]
            if j > 0 or (model != MODEL_PLANT_STEP1 and pv.step_mode == STEP_WHOLE):
                _mj_step(pv.model_address, pv.data_address)
            elif model == MODEL_PLANT_STEP1:
                _mj_step2(pv.model_address, pv.data_address)     # the rest of the step mj_step1 began
            else:                                            # the rest of mj_step after its mj_forward
                _mj_checkAcc(pv.model_address, pv.data_address)
                if pv.step_mode == STEP_EULER:
                    _mj_Euler(pv.model_address, pv.data_address)
                elif pv.step_mode == STEP_RK4:
                    _mj_RungeKutta(pv.model_address, pv.data_address, 4)
                else:
                    _mj_implicit(pv.model_address, pv.data_address)
        total = 0
        for w in range(pv.warning_numbers.shape[0]):
            total += pv.warning_numbers[w]
        vmax = 0.0
        for i in range(n):
            v = abs(pv.qvel[pv.dq_address[i]])
            if not v <= vmax:
                vmax = v
        if total != warning_count or not vmax <= pv.max_joint_speed_rad_s:
            return k + 1, True
    return k1, False


#: the tick with the law and the belief's kernels as arguments: compiled in every process (numba
#: cannot cache a function whose arguments are functions); the fallback of :func:`tick_for`
run_ticks = numba.njit(nogil=True)(_ticks)
#: the tick's source, read once at import (the file on disk may change while a process runs)
_TICK_SOURCE = inspect.getsource(_ticks)

#: MuJoCo's C functions the tick calls (each imported as ``_<name>``, here and in a generated tick)
_MJ_CALLS = ("mj_checkAcc", "mj_checkPos", "mj_checkVel", "mj_Euler", "mj_forward", "mj_implicit", "mj_kinematics",
             "mj_RungeKutta", "mj_step", "mj_step2")
_GENERATED = "afismc_tick_"
_ticks_made: dict[tuple, object] = {}
_TICK_ARGS = ("k0, k1, pv, warning_count, inp, rec, sums, params, state, out, model, belief_floats, "
              "belief_ints, lp, ls")


def _importable(fn) -> tuple[str, str] | None:
    """(module, name) by which a fresh process imports the compiled function ``fn``, or None (a
    law from a file loaded by its path, a closure)."""
    py = getattr(fn, "py_func", None)
    mod = sys.modules.get(getattr(py, "__module__", None) or "")
    if mod is None or mod.__name__.startswith(_GENERATED):
        return None
    spec = getattr(mod, "__spec__", None)
    try:
        found = importlib.util.find_spec(mod.__name__)
    except (ImportError, ValueError):
        return None
    if spec is None or found is None or found.origin != spec.origin or not found.origin:
        return None
    names = [k for k, v in vars(mod).items() if v is fn]
    return (mod.__name__, sorted(names)[0]) if names else None


def _source(path: str) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def tick_for(law, terms, gravity):
    """The tick of :func:`run_ticks` with ``law``, ``terms`` and ``gravity`` compiled into it: one
    generated module per combination (``<cache>/ticks/tick_<hash>.py``, its three kernels imported
    as module globals), whose ``run_ticks`` numba caches (``cache=True``), so a fresh process loads
    it instead of compiling it (4-6 CPU-s a combination).  Called as ``run_ticks`` is, without the
    three functions.  A combination one of whose functions a fresh process cannot import by name
    (a law loaded from a file path) gets :func:`run_ticks` itself, with the functions bound."""
    key = (law, terms, gravity)
    made = _ticks_made.get(key)
    if made is not None:
        return made
    names = [_importable(f) for f in key]
    if any(n is None for n in names):
        def bound(k0, k1, pv, warning_count, inp, rec, sums, params, state, out, model, belief_floats,
                  belief_ints, lp, ls):
            return run_ticks(k0, k1, pv, warning_count, inp, rec, sums, law, params, state, out, model, terms,
                             gravity, belief_floats, belief_ints, lp, ls)
        _ticks_made[key] = bound
        return bound
    source = _TICK_SOURCE
    lines = source.splitlines()
    body_start = jit.parse(source).body[0].body[0].end_lineno       # the statements after the docstring
    header = ["# generated by afismc.sim.kernel.tick_for: the tick with its law and belief compiled in",
              "import numpy as np", "", "from afismc.jit import numba",
              *(f"from afismc.robots.mjc import {name} as _{name}" for name in _MJ_CALLS),
              "from afismc.sim.metrics import accumulate",
              "from afismc.sim.kernel import MODEL_PLANT_STEP1, actuate_step",
              "from afismc.sim.plant import STEP_EULER, STEP_RK4, STEP_WHOLE"]
    for (module, name), alias in zip(names, ("law", "terms", "gravity")):
        header.append(f"from {module} import {name} as {alias}")
        origin = sys.modules[module].__spec__.origin
        if not module.startswith("afismc."):      # afismc's own sources are in the cache's key already
            header.append(f"# {module}: sha256 {hashlib.sha256(_source(origin)).hexdigest()}")
    text = "\n".join(header + ["", "", "@numba.njit(cache=True, nogil=True)", f"def run_ticks({_TICK_ARGS}):"]
                     + lines[body_start:]) + "\n"
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    folder = cache_root() / "ticks"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"tick_{digest}.py"
    if not path.is_file() or _source(str(path)) != text.encode():
        tmp = folder / f".tick_{digest}.{os.getpid()}.{threading.get_ident()}.tmp"
        tmp.write_text(text)
        os.replace(tmp, path)                     # whole or not at all: processes may race to write it
    spec = importlib.util.spec_from_file_location(_GENERATED + digest, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module               # numba's cache finds the module of a cached function by name
    spec.loader.exec_module(module)
    made = _CompiledOnce(module.run_ticks, folder / f"tick_{digest}.lock")
    _ticks_made[key] = made
    return made


class _CompiledOnce:
    """A generated tick whose first call in a process (where numba compiles it, or loads it from
    its cache) holds ``<cache>/ticks/tick_<hash>.lock`` exclusively (``fcntl.flock``, released
    with the process if it dies): processes that start together on a cold cache (pytest-xdist's
    workers, a study's or Ray's workers) then compile each tick once, the others loading it from
    the cache the first has written, instead of each compiling it (12-25 CPU-s a tick).  Later
    calls go straight to the compiled tick."""

    def __init__(self, tick, lock_path):
        self.tick, self.lock_path, self.ready = tick, lock_path, False

    def __call__(self, *args):
        if self.ready:
            return self.tick(*args)
        import fcntl

        try:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError:                               # no lock to take (a read-only cache): compile alone
            fd = None
        try:
            if fd is not None:
                fcntl.flock(fd, fcntl.LOCK_EX)
            result = self.tick(*args)
        finally:
            if fd is not None:
                os.close(fd)                          # closing the file releases the lock
        self.ready = True
        return result
