"""Running cases: one run with its record and logs (:func:`run_case`), many runs (:func:`run_batch`).

Both go through one tick, :func:`afismc.sim.kernel.run_ticks`: a run is an assembled case
(:func:`afismc.sim.case.assemble`) plus the arrays the tick reads and writes (:class:`Run`).  A
single run records every signal of :mod:`afismc.signals` and hands it to its sinks block by
block; a run of a batch records nothing unless asked and keeps only its online metric sums, so a
batch's memory does not grow with the run length.  Run k of a batch is ``run_case`` of the same
case: the same tick on the same draws.

``engine="python"`` runs the same tick written in Python (the plant's and the controller's public
methods); it is the oracle the tests hold the compiled tick to, bit for bit.

A diverging simulation raises after the samples so far are recorded (they stay in the result and
in every log); a batch marks the run failed (``ok`` false, the time) and goes on with the others.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Literal

import numpy as np

from afismc import interrupts
from afismc.controllers.user import failure
from afismc.robots.mjc import callbacks_off
from afismc.signals import (
    CONTROLLER_PREFIX,
    DDQ_DES_RAD_S2,
    DERIVED,
    DISTURBANCE_NM,
    DQ_DES_RAD_S,
    MEASURED,
    Q_DES_RAD,
    TIP_DES_M,
)
from afismc.signals import units as signals_units
from afismc.sim import metrics, realism, references
from afismc.sim.case import Assembled, CaseConfig, assemble, check_record_size
from afismc.sim.kernel import MODEL_FLAGS, MODEL_PLANT_STEP1, CaseInputs, Recording, no_recording, tick_for
from afismc.sim.plant import DivergenceError
from afismc.sim.results import BatchResult, RunResult, compute_metrics
from afismc.sim.sinks import Sink, SinkWriter

Engine = Literal["compiled", "python"]


class Run:
    """One assembled case with the arrays the tick reads and writes; advanced by :meth:`advance`.

    ``record`` keeps every signal; ``online`` accumulates the metric sums tick by tick (a run that
    records and computes its metrics from the record passes False: each metric once).
    """

    def __init__(self, a: Assembled, record: bool, online: bool = True):
        self.a = a
        plant, ctrl = a.plant, a.controller
        N, n, nb = len(a.t_s), plant.n_joints, len(plant.body_names)
        d = a.draws
        empty = np.zeros((0, n))
        self.inputs = CaseInputs(a.q_des_rad, a.dq_des_rad_s, a.ddq_des_rad_s2, a.tip_des_m,
                                 empty if d.noise_q_rad is None else d.noise_q_rad,
                                 empty if d.noise_dq_rad_s is None else d.noise_dq_rad_s,
                                 d.disturbance_amplitude_nm, a.disturbance_wave, float(d.input_gain),
                                 plant.torque_limit_nm, float(plant.control_period_s))
        n_sig = len(ctrl.SIGNALS)
        if record:
            shape = {s.name: s.shape(N, n, nb) for s in MEASURED}
            arrays = {f: np.full(shape[f], np.nan) for f in Recording._fields[:-1]}
            self.rec = Recording(**arrays, ctrl=np.full((n_sig, N, n), np.nan))
        else:
            self.rec = no_recording(n, nb, n_sig)
        ref = a.case.reference
        self.sums = (metrics.new_sums(n, (a.q0_dq0[0], a.q_des_rad[-1], ref.step_time_s)
                                      if isinstance(ref, references.StepRef) else None)
                     if online else metrics.no_sums())
        self.k = 0                                  # ticks done
        #: (q rad, dq rad/s) of the plant at the tick :meth:`measure` last read, filled in place each
        #: tick (allocated once: copy to keep)
        self.true_state: tuple[np.ndarray, np.ndarray] = (np.empty(n), np.empty(n))
        plant.reset(*a.q0_dq0)
        self._law = ctrl.compiled() if ctrl.is_compiled() else None     # a numpy law: the Python tick
        self._view = plant.kernel_view()
        self._kernels = ctrl.ctx.belief.kernels()
        c = a.case
        self.loop = realism.loop_params(c.actuator, c.sensor, plant.timestep_s, plant.control_period_s,
                                        f"case {c.name!r}")
        self.loop_state = realism.loop_state(self.loop, n, plant.n_substeps)
        #: the tick's belief flag (:data:`afismc.sim.kernel.MODEL_FLAGS`, or MODEL_PLANT_STEP1 where the
        #: belief is the plant's own model and the controller sees the true state)
        self._model_flag = MODEL_FLAGS[self._law.model] if self._law is not None else 0
        fused = getattr(ctrl.ctx.belief, "fused_kernels", None)
        true_state = (d.noise_q_rad is None and d.noise_dq_rad_s is None and self.loop.q_resolution_rad == 0.0
                      and self.loop.velocity_mode == 0)
        if self._model_flag == MODEL_FLAGS["full"] and true_state and fused is not None:
            kernels = fused(plant)
            if kernels is not None:
                self._kernels, self._model_flag = kernels, MODEL_PLANT_STEP1

    @property
    def n_steps(self) -> int:
        return len(self.a.t_s)

    def signals(self) -> dict[str, np.ndarray]:
        """name -> the run's recorded array (N, ...): reference, measured and controller signals."""
        a = self.a
        out = {Q_DES_RAD: a.q_des_rad, DQ_DES_RAD_S: a.dq_des_rad_s, DDQ_DES_RAD_S2: a.ddq_des_rad_s2,
               DISTURBANCE_NM: a.disturbance_nm(), TIP_DES_M: a.tip_des_m}
        out.update({f: getattr(self.rec, f) for f in Recording._fields[:-1]})
        out.update({CONTROLLER_PREFIX + s: self.rec.ctrl[i] for i, s in enumerate(a.controller.SIGNALS)})
        return out

    def advance(self, k_end: int, engine: Engine = "compiled") -> None:
        """Ticks up to ``k_end``; raises :class:`DivergenceError` (``self.k`` ticks are recorded).
        MuJoCo's global callbacks are off while it steps (:func:`afismc.robots.mjc.callbacks_off`)."""
        with callbacks_off():
            self._advance(k_end, engine)

    def _advance(self, k_end: int, engine: Engine) -> None:
        plant = self.a.plant
        while self.k < k_end:
            if engine == "compiled" and self._law is not None:
                b, law = self._kernels, self._law
                tick = tick_for(law.law, b.terms, b.gravity)
                try:
                    done, check = tick(self.k, k_end, self._view, plant.warning_count, self.inputs, self.rec,
                                       self.sums, law.params, law.state, law.out, self._model_flag,
                                       b.floats, b.ints, self.loop, self.loop_state)
                except Exception as exc:            # a user's compiled law: its error, exit 2
                    spec = getattr(type(self.a.controller), "USER_SPEC", None)
                    if spec is None:
                        raise
                    from numba.core.errors import NumbaError
                    where = ("its compiled law does not compile" if isinstance(exc, NumbaError) else
                             f"its compiled law failed in ticks {self.k}..{k_end - 1}")
                    raise failure(spec, where, exc) from None
                plant.invalidate_derived()
                self.a.controller.ticks += done - self.k
                self.k = done
                if check:
                    plant.check()           # raises DivergenceError, or accepts a harmless warning
            else:
                self._python_ticks(k_end)

    def _python_ticks(self, k_end: int) -> None:
        """The tick in Python, step by step as :func:`afismc.sim.kernel.run_ticks` does it (the oracle):
        :meth:`measure`, the law, :meth:`apply`."""
        inp, ctrl = self.inputs, self.a.controller
        for k in range(self.k, k_end):
            interrupts.check()                    # every tick: a slow law is stopped within one tick
            qm, dqm = self.measure()                                         # 1. measure
            tau = ctrl(qm[None], dqm[None], inp.q_des_rad[k:k + 1], inp.dq_des_rad_s[k:k + 1],  # 2-3.
                       inp.ddq_des_rad_s2[k:k + 1])[0]                       # 4. saturated
            self.apply(tau)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees at tick ``self.k``: (q rad, dq rad/s) measured (the encoder's
        noise and quantization, the velocity as measured or estimated: :mod:`afismc.sim.realism`).
        Call it once per tick, then :meth:`apply` (the estimator keeps the last angle); the true
        state of the tick is then :attr:`true_state`."""
        inp, plant, lp, ls = self.inputs, self.a.plant, self.loop, self.loop_state
        k, n = self.k, plant.n_joints
        q, dq = self.true_state
        plant.joint_state_into(q, dq)
        qm = q + inp.noise_q_rad[k] if inp.noise_q_rad.shape[0] else q.copy()
        if lp.q_resolution_rad > 0.0:
            qm = lp.q_resolution_rad * np.floor(qm / lp.q_resolution_rad + 0.5)
        if lp.velocity_mode == 0:
            dqm = dq + inp.noise_dq_rad_s[k] if inp.noise_dq_rad_s.shape[0] else dq.copy()
        else:
            dqm = np.zeros(n) if k == 0 else (qm - ls.q_prev) / inp.dt_s
            ls.q_prev[:] = qm
            if lp.velocity_mode == 2:
                ls.v_filt[:] = ls.v_filt + lp.velocity_alpha * (dqm - ls.v_filt)
                dqm = ls.v_filt.copy()
        return qm, dqm

    def apply(self, tau: np.ndarray) -> None:
        """Tick ``self.k`` with the commanded torque ``tau`` (N m, (n,), already saturated): the
        motors' gain and dynamics, the record and metrics, the physics step; then ``self.k`` + 1."""
        a, inp, rec = self.a, self.inputs, self.rec
        plant, ctrl = a.plant, a.controller
        k, (q, dq) = self.k, self.true_state
        lp, ls, S = self.loop, self.loop_state, plant.n_substeps
        applied = tau * inp.input_gain
        if not lp.plain:
            ls.ring[k % ls.ring.shape[0]] = applied
            motor = [realism.motor_output(lp, ls, k * S + j, S) for j in range(S)]
        tip = plant.tip_position()                                           # 5. record
        if rec.q_rad.shape[0] > 0:
            rec.q_rad[k], rec.dq_rad_s[k] = q, dq
            rec.tau_cmd_nm[k], rec.tau_applied_nm[k] = tau, applied if lp.plain else motor[0]
            rec.tip_m[k] = tip
            plant.body_poses_into(rec.body_pos_m[k], rec.body_quat_wxyz[k])
            rec.ctrl[:, k] = ctrl.signal_block[:, 0]
        if self.sums.joint.shape[1]:
            metrics.accumulate(self.sums, k * inp.dt_s, q, inp.q_des_rad[k], tau, tip, inp.tip_des_m[k],
                               inp.torque_limit_nm)
        self.k = k + 1
        external = inp.disturbance_amplitude_nm * inp.disturbance_wave[k]
        if lp.plain:
            plant.step(applied, external)                                    # 6. step
        else:
            plant.step(lambda j: motor[j], external)


def run_case(case: CaseConfig, sinks: tuple[Sink, ...] = (), progress=None, flush_every: int = 500,
             engine: Engine = "compiled") -> RunResult:
    """Run one case to the end (or to a divergence, recorded in ``result.error``), recording it.

    ``progress(k, n)`` is called every ``flush_every`` ticks; sinks receive the recorded rows in
    blocks of ``flush_every`` ticks, on a background thread (:class:`afismc.sim.sinks.SinkWriter`).
    """
    wall0 = time.perf_counter()
    check_record_size(case)
    run = Run(assemble(case), record=True, online=False)      # its metrics: once, from its arrays
    plant, N = run.a.plant, run.n_steps
    t, signals = run.a.t_s, run.signals()
    units = signals_units(list(signals) + [s.name for s in DERIVED], run.a.controller.SIGNAL_UNITS)
    context = {"plant": plant.describe(), "n_steps": N, "units": units}
    for s in sinks:
        s.open(case, plant, list(signals), context)
    writer = SinkWriter(sinks)
    error: str | None = None
    raised: BaseException | None = None
    flushed = 0
    try:
        while run.k < N:
            interrupts.check()
            run.advance(min(N, flushed + flush_every), engine)
            writer.write(flushed, run.k, t, signals)
            flushed = run.k
            if progress is not None:
                progress(run.k, N)
    except DivergenceError as exc:
        error = str(exc)
    except interrupts.Interrupted as exc:   # a signal: finish the logs (marked failed), then go on
        error, raised = str(exc), exc
    except BaseException as exc:     # a bug: finish the logs (marked failed), then re-raise
        error, raised = f"{type(exc).__name__}: {exc}", exc
    k_done = run.k
    if k_done < N:
        t = t[:k_done]
        signals = {k: v[:k_done] for k, v in signals.items()}
    try:
        if k_done > flushed:
            writer.write(flushed, k_done, t, signals)
        writer.finish()
    except BaseException as exc:     # a sink failed: still close every sink (marked failed)
        if raised is None:
            error, raised = f"{type(exc).__name__}: {exc}", exc
    result = RunResult(case, plant.describe(), t, signals, error=error)
    result.metrics = compute_metrics(result, plant.torque_limit_nm)
    result.wall_s = time.perf_counter() - wall0
    if progress is not None:
        progress(k_done, N)                 # where it ended (a failed run does not read 100 %)
    close_error = None
    for s in sinks:
        try:
            s.close(result)
        except BaseException as exc:     # close every sink; report the first failure
            close_error = close_error or exc
    if isinstance(raised, interrupts.Interrupted):
        raised.partial = result
    if raised is not None:
        raise raised
    if close_error is not None:
        raise close_error
    return result


def run_batch(cases: list[CaseConfig], *, threads: int = 0, record: bool = False, progress=None,
              engine: Engine = "compiled", block: int = 1000) -> BatchResult:
    """Run ``cases`` (any mix: each run is its own case) on ``threads`` threads (0 = every core).

    Each run's arithmetic is independent of the others and of the threads, so the results do not
    depend on ``threads`` (tested).  ``record`` keeps every run's signals (memory grows with
    runs x ticks); without it a run keeps its metric sums only.  ``progress(done, total)`` counts
    simulated ticks over all runs.
    """
    wall0 = time.perf_counter()
    B = len(cases)
    if B == 0:
        raise ValueError("run_batch needs at least one case")
    n_threads = max(1, min(B, threads or os.cpu_count() or 1))
    results: list = [None] * B
    done = [0] * n_threads
    total = sum(c.n_steps for c in cases)
    next_run = iter(range(B))
    lock = threading.Lock()
    errors: list[BaseException] = []

    def work(w: int) -> None:
        controllers: dict = {}
        try:
            while True:
                with lock:
                    i = next(next_run, None)
                if i is None or errors:
                    return
                results[i] = _batch_run(cases[i], controllers, record, engine, block,
                                        lambda k, w=w, base=done[w]: done.__setitem__(w, base + k))
        except BaseException as exc:           # re-raised in the caller's thread
            errors.append(exc)

    workers = [threading.Thread(target=work, args=(w,), daemon=True) for w in range(n_threads)]
    for w in workers:
        w.start()
    while any(w.is_alive() for w in workers):
        for w in workers:
            w.join(timeout=0.2)
        if progress is not None:
            progress(sum(done), total)
    if errors:
        raise errors[0]
    return _collect(cases, results, record, time.perf_counter() - wall0, n_threads)


def _batch_run(case: CaseConfig, controllers: dict, record: bool, engine: Engine, block: int, tick) -> dict:
    """One run of a batch: its draws, metrics (online sums, or the record's), outcome."""
    key = (case.controller, case.controller_params, case.plant, case.belief, case.belief_model, case.control_period_s)
    a = assemble(case, controllers.get(key))
    controllers.setdefault(key, a.controller)
    run = Run(a, record)
    error, failed_at = None, np.nan
    try:
        while run.k < run.n_steps:
            interrupts.check()
            run.advance(min(run.n_steps, run.k + block), engine)
            tick(run.k)
    except DivergenceError as exc:
        error, failed_at = str(exc), exc.time_s
    out = {"link_scales": a.draws.link_scales, "amplitude": a.draws.disturbance_amplitude_nm,
           "error": error, "failed_at_s": failed_at,
           "metrics": metrics.finish_sums(run.sums, a.plant.control_period_s)}
    if record:
        out["signals"] = run.signals()
    tick(run.n_steps)
    return out


def _stack(rows) -> np.ndarray:
    """Rows as one float array, or an object array of rows when their lengths differ (a batch
    that mixes arms with different joint counts)."""
    try:
        return np.array(rows, dtype=float)
    except ValueError:
        out = np.empty(len(rows), dtype=object)
        out[:] = [np.asarray(r, dtype=float) for r in rows]
        return out


def _collect(cases, results, record: bool, wall_s: float, n_threads: int) -> BatchResult:
    ok = np.array([r["error"] is None for r in results])
    names = results[0]["metrics"].keys()
    m = {k: _stack([r["metrics"][k] for r in results]) for k in names}
    for k, v in m.items():
        if v.dtype == object:
            for i in np.flatnonzero(~ok):
                v[i] = np.full_like(v[i], np.nan)
        else:
            v[~ok] = np.nan
    signals = None
    if record:
        signals = {k: np.stack([r["signals"][k] for r in results]) for k in results[0]["signals"]}
    return BatchResult(list(cases), _stack([r["link_scales"] for r in results]),
                       _stack([r["amplitude"] for r in results]), m, ok,
                       np.array([r["failed_at_s"] for r in results], dtype=float), [r["error"] for r in results],
                       wall_s=wall_s, steps=max(c.n_steps for c in cases), signals=signals,
                       timings={"threads": n_threads})


__all__ = ["Run", "run_case", "run_batch", "RunResult", "BatchResult"]
