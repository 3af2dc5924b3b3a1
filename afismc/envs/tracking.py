"""``afismc/Tracking-v0``: a case of an experiment file as a Gymnasium environment.

The plant, belief, reference, uncertainty, realism (delay, motor lag, encoder) and draws are the
case's, exactly as ``afismc run`` builds them (:func:`afismc.sim.case.assemble`); one step is one
control tick of :class:`afismc.sim.simulate.Run` (:meth:`~afismc.sim.simulate.Run.measure`, the
policy, :meth:`~afismc.sim.simulate.Run.apply`), so a policy that computes what a law computes
gives that law's run bit for bit.

* **observation** (5 n,) float64: measured q (rad) and dq (rad/s) as the controller sees them (with
  the case's noise, quantization and velocity estimate), then q_d (rad), dq_d (rad/s) and ddq_d
  (rad/s^2) of this tick;
* **action** (n,): a joint torque command in N m (``action="torque"``), or a residual added to the
  case's own law's torque (``action="residual"``); either is saturated to the motors' limits, as
  the law's is (eq. 3.60);
* **reward**: -|e|^2 (rad^2, e = q - q_d the true error this tick) minus ``chattering_weight`` x
  |tau_k - tau_{k-1}|_1 (N m; the weight in rad^2 / (N m));
* the episode **truncates** after the case's ``duration_s`` (its last observation is the state
  after the last tick beside the last tick's reference), and **terminates** when the simulation
  diverges (``info["error"]`` says where).  ``info["metrics"]`` at the end holds the run's metrics
  (``rms_rad``, ``chattering_nm_per_s``, ...), as ``afismc run`` reports them.

``reset(seed=s)`` runs the case with ``seed = s`` (its draws: masses, noise, disturbances); without
a seed, the case's own.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from afismc.controllers.base import saturate
from afismc.errors import ConfigError
from afismc.experiment import load_experiment
from afismc.shipped import experiment_path
from afismc.sim import metrics
from afismc.sim.case import assemble
from afismc.sim.plant import DivergenceError
from afismc.sim.simulate import Run


class TrackingEnv(gymnasium.Env):
    """One case of an experiment file, tick by tick (the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, experiment: str | Path = "ramp", case: str | None = None,
                 action: Literal["torque", "residual"] = "torque", chattering_weight: float = 0.0):
        exp = load_experiment(experiment_path(experiment))
        names = [c.name for c in exp.cases]
        if case is None:
            chosen = exp.cases[0]
        elif case in names:
            chosen = exp.cases[names.index(case)]
        else:
            raise ConfigError(f"{exp.path}: case {case!r} is not a case of it; allowed: "
                              + ", ".join(repr(n) for n in names))
        if action not in ("torque", "residual"):
            raise ConfigError(f"afismc/Tracking-v0: action = {action!r}; allowed: 'torque', 'residual'")
        if not (np.isfinite(chattering_weight) and chattering_weight >= 0.0):
            raise ConfigError(f"afismc/Tracking-v0: chattering_weight = {chattering_weight!r}; allowed: a number >= 0")
        self.case = chosen
        self.mode = action
        self.chattering_weight = float(chattering_weight)
        self.run: Run | None = None
        probe = assemble(chosen)
        self.n_joints = probe.plant.n_joints
        self.torque_limit_nm = np.asarray(probe.plant.torque_limit_nm, dtype=float)
        n = self.n_joints
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5 * n,), dtype=np.float64)
        self.action_space = spaces.Box(-self.torque_limit_nm, self.torque_limit_nm, dtype=np.float64)

    def _observe(self) -> np.ndarray:
        run = self.run
        assert run is not None
        k, inp = run.k, run.inputs
        if k < run.n_steps:
            self._measured = run.measure()
            j = k
        else:                                            # after the last tick: the true state
            q, dq = np.empty(self.n_joints), np.empty(self.n_joints)
            run.a.plant.joint_state_into(q, dq)
            self._measured = (q, dq)
            j = run.n_steps - 1
        qm, dqm = self._measured
        return np.concatenate([qm, dqm, inp.q_des_rad[j], inp.dq_des_rad_s[j], inp.ddq_des_rad_s2[j]])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        case = self.case if seed is None else dataclasses.replace(self.case, seed=int(seed))
        self.run = Run(assemble(case), record=False)
        self._last_tau = np.zeros(self.n_joints)
        return self._observe(), {"k": 0, "t_s": 0.0}

    def step(self, action):
        run = self.run
        if run is None or run.k >= run.n_steps:
            raise RuntimeError("afismc/Tracking-v0: step() after the episode ended; call reset()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (self.n_joints,) or not np.all(np.isfinite(a)):
            raise ValueError(f"afismc/Tracking-v0: the action must be {self.n_joints} finite torques (N m), got "
                             f"{np.asarray(action)!r}")
        k, inp = run.k, run.inputs
        qm, dqm = self._measured
        if self.mode == "residual":
            law = run.a.controller(qm[None], dqm[None], inp.q_des_rad[k:k + 1], inp.dq_des_rad_s[k:k + 1],
                                   inp.ddq_des_rad_s2[k:k + 1])[0]
            a = law + a
        tau = saturate(a, self.torque_limit_nm)
        q_true = run.true_state[0]
        e = q_true - inp.q_des_rad[k]
        reward = -float(e @ e) - self.chattering_weight * float(np.abs(tau - self._last_tau).sum() if k else 0.0)
        self._last_tau = tau
        info: dict[str, Any] = {"k": k + 1, "t_s": (k + 1) * inp.dt_s}
        terminated = False
        try:
            run.apply(tau)                          # the plant's step checks it (DivergenceError)
        except DivergenceError as exc:
            terminated, info["error"] = True, str(exc)
        truncated = not terminated and run.k >= run.n_steps
        obs = self._observe() if not terminated else np.concatenate(
            [qm, dqm, inp.q_des_rad[k], inp.dq_des_rad_s[k], inp.ddq_des_rad_s2[k]])
        if terminated or truncated:
            info["metrics"] = metrics.finish_sums(run.sums, inp.dt_s)
        return obs, reward, terminated, truncated, info
