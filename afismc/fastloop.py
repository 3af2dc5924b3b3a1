"""The control loop compiled: the same loop as :func:`afismc.experiment.run_case`, step for step.

For a controller whose law is compiled (:meth:`ISMC.compiled_law`: ISMC, AFISMC) and a belief
whose model is compiled (``compiled_terms``: every shipped belief), the whole tick (measure,
model, law, saturation, record, physics) runs in one compiled function per block of ticks, which
calls MuJoCo's C ``mj_kinematics`` and ``mj_step`` on the plant's own ``MjModel``/``MjData``
through ctypes.  Everything else is unchanged: the same arrays are recorded, the sinks get the
same blocks, and a divergence is diagnosed by :meth:`Plant._check` from the same state.  The
tests check that it gives bit for bit what the Python loop gives.  Where it does not apply (other
controllers, a MuJoCo library it cannot find), ``run_case`` runs the Python loop.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numba
import numpy as np


def _library():
    here = os.path.dirname(mujoco.__file__)
    for path in sorted(glob.glob(os.path.join(here, "libmujoco.so*"))) + sorted(
            glob.glob(os.path.join(here, "libmujoco*.dylib"))):
        try:
            return ctypes.CDLL(path)
        except OSError:
            continue
    return None


_LIB = _library()
if _LIB is not None:
    _proto = ctypes.CFUNCTYPE(None, ctypes.c_size_t, ctypes.c_size_t)
    _mj_step = _proto(ctypes.cast(_LIB.mj_step, ctypes.c_void_p).value)
    _mj_kinematics = _proto(ctypes.cast(_LIB.mj_kinematics, ctypes.c_void_p).value)
else:                                              # pragma: no cover - no shared library found
    _mj_step = _mj_kinematics = None

AVAILABLE = _LIB is not None


@numba.njit(nogil=True)
def _run_block(k0, k1, m_addr, d_addr, n_sub, qpos, qvel, ctrl_in, qfrc, site_xpos, xpos, xquat,
               warn_numbers, warn_total, qadr0, dadr0, aid0, site, max_speed, gain, noisy_q, noisy_dq,
               noise_q, noise_dq, dist, q_des, dq_des, ddq_des, lim, terms, pf, pi, law,
               par, cfg, state, out, f2f, f2i, f1f, f1i,
               rec_q, rec_dq, rec_cmd, rec_applied, rec_tip, rec_pos, rec_quat, rec_ctrl):
    """Ticks k0..k1; returns the ticks done and whether the plant needs a divergence check."""
    n = rec_q.shape[1]
    nb = rec_pos.shape[1]
    n_sig = rec_ctrl.shape[0]
    M0 = np.empty((1, n, n))
    N0 = np.empty((1, n))
    qm = np.empty((1, n))
    dqm = np.empty((1, n))
    for k in range(k0, k1):
        for i in range(n):                                   # measure
            q = qpos[qadr0 + i]
            dq = qvel[dadr0 + i]
            rec_q[k, i] = q
            rec_dq[k, i] = dq
            qm[0, i] = q + noise_q[k, i] if noisy_q else q
            dqm[0, i] = dq + noise_dq[k, i] if noisy_dq else dq
        terms(pf, pi, qm, dqm, M0, N0)                       # the belief's M0, N0
        cfg[6] = 1.0 if k == 0 else 0.0
        law(0, 1, qm, dqm, q_des[k:k + 1], dq_des[k:k + 1], ddq_des[k:k + 1], M0, N0,
            par, cfg, state, out, f2f, f2i, f1f, f1i)        # the law, one tick
        for i in range(n):                                   # saturate, actuate
            tau = out[0, 0, i]
            if tau > lim[i]:
                tau = lim[i]
            if tau < -lim[i]:
                tau = -lim[i]
            applied = tau * gain
            rec_cmd[k, i] = tau
            rec_applied[k, i] = applied
            ctrl_in[aid0 + i] = applied
            qfrc[dadr0 + i] = dist[k, i]
        _mj_kinematics(m_addr, d_addr)                       # record the poses of this state
        for j in range(3):
            rec_tip[k, j] = site_xpos[site, j]
        for b in range(nb):
            for j in range(3):
                rec_pos[k, b, j] = xpos[b + 1, j]
            for j in range(4):
                rec_quat[k, b, j] = xquat[b + 1, j]
        for s in range(n_sig):
            for i in range(n):
                rec_ctrl[s, k, i] = out[1 + s, 0, i]
        for _ in range(n_sub):                               # physics
            _mj_step(m_addr, d_addr)
        total = 0
        for w in range(warn_numbers.shape[0]):
            total += warn_numbers[w]
        vmax = 0.0
        for i in range(n):
            v = abs(qvel[dadr0 + i])
            if not v <= vmax:
                vmax = v
        if total != warn_total or not vmax <= max_speed:
            return k + 1, True
    return k1, False


class CompiledLoop:
    """The compiled loop of one case (see the module docstring); ``None`` from :func:`plan` if not."""

    def __init__(self, plant, ctrl, law, terms, case, noise_q, noise_dq, dist, ref, rec, ctrl_block, gain):
        self.plant, self.ctrl = plant, ctrl
        self.law, self.law_arrays = law
        self.terms = terms
        d = plant.data
        u = case.uncertainty
        self.args_head = (plant.model._address, d._address, plant.n_substeps, d.qpos, d.qvel, d.ctrl,
                          d.qfrc_applied, d.site_xpos, d.xpos, d.xquat)
        self.args_mid = (int(plant._qadr[0]), int(plant._dadr[0]), int(plant._aid[0]), int(plant._site),
                         float(plant.options.max_joint_speed_rad_s), float(gain),
                         bool(u.noise_q_rad), bool(u.noise_dq_rad_s),
                         np.ascontiguousarray(noise_q), np.ascontiguousarray(noise_dq),
                         np.ascontiguousarray(dist), *ref, plant.torque_limit_nm)
        self.rec = rec
        self.ctrl_block = ctrl_block

    def run(self, k0: int, k1: int) -> tuple[int, bool]:
        """Ticks k0..k1; (ticks done, True if the plant must be checked for a divergence)."""
        p = self.plant
        kernel, pf, pi = self.terms
        done, check = _run_block(k0, k1, *self.args_head, p._warn_numbers, p._warn_total, *self.args_mid,
                                 kernel, pf, pi, self.law, *self.law_arrays, *self.rec, self.ctrl_block)
        p._fresh = ""
        self.ctrl.ticks += done - k0
        return done, check


def plan(plant, ctrl, case, noise_q, noise_dq, dist, ref, rec, ctrl_block, gain):
    """A :class:`CompiledLoop` for this case, or None where the Python loop must run."""
    if not AVAILABLE or not hasattr(ctrl, "compiled_law") or ctrl.batch != 1:
        return None
    belief = ctrl.ctx.belief
    if not hasattr(belief, "compiled_terms"):
        return None
    if not plant._contiguous:            # the compiled loop addresses joints 0..n-1 directly
        return None
    return CompiledLoop(plant, ctrl, ctrl.compiled_law(), belief.compiled_terms(), case, noise_q, noise_dq,
                        dist, ref, rec, ctrl_block, gain)
