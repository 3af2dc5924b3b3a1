"""Monte Carlo over uncertainty: many runs of one case, stepped together.

Run k of a study is the template case with its seed replaced by :func:`run_seed` (S, k); from
that seed it draws exactly what a single run draws (plant masses and inertias within
``uncertainty.param_spread``, disturbance amplitudes within ``disturbance_spread``, encoder noise),
in the same order, so run k of a batch equals ``run_case`` of the same case (a test checks it to
1e-12).  The batch steps every plant with ``mujoco.batch.Batch`` (each simulation on its own
compiled model, the GIL released, all cores) and the controller once per tick for the whole
batch (the controllers take a leading batch axis).  Metrics are accumulated per tick, so memory
does not grow with the run length unless ``record`` asks for the trajectories.

A diverging run stops (its metrics say so, ``ok`` false, with the time); the others go on.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numba
import numpy as np
from mujoco import batch as mjbatch

from . import references, uncertainty
from .beliefs import make_belief
from .config import ConfigError, to_dict
from .controllers import Context, make_controller
from .experiment import CaseConfig, Experiment, MonteCarloConfig, initial_state, safe_name, tip_function
from .metrics import ALL_METRICS
from .plant import MODELS, Plant, build_spec


def run_seed(study_seed: int, k: int) -> int:
    """The seed of run k of a study (independent streams from one SeedSequence)."""
    return int(np.random.SeedSequence([int(study_seed), int(k)]).generate_state(1, np.uint32)[0])


#: per-run metrics, accumulated tick by tick (the names and meanings of :mod:`afismc.metrics`)
RUN_METRICS = {k: ALL_METRICS[k] for k in ("rms_rad", "max_abs_error_rad", "iae_rad_s", "itae_rad_s2",
                                            "control_energy_nm2_s", "saturation_fraction", "cartesian_rms_m")}


@dataclass
class BatchResult:
    """A batch of runs: their cases, draws, per-run metrics and (optionally) trajectories."""
    cases: list[CaseConfig]
    link_scales: np.ndarray              # (B, n_links) factor on each link's mass (and inertia)
    metrics: dict[str, np.ndarray]       # RUN_METRICS name -> (B,), plus per-joint RMS (B, n)
    ok: np.ndarray                       # (B,) bool
    failed_at_s: np.ndarray              # (B,) time of divergence, s (nan if none)
    wall_s: float = 0.0
    steps: int = 0
    q_rad: np.ndarray | None = None      # (B, N, n) when recorded
    tau_cmd_nm: np.ndarray | None = None
    timings: dict = field(default_factory=dict)


def _check_compatible(cases: list[CaseConfig]) -> None:
    c0 = cases[0]
    same = ("controller", "controller_params", "belief", "reference", "duration_s", "control_period_s",
            "start")
    for c in cases[1:]:
        for key in same:
            if getattr(c, key) != getattr(c0, key):
                raise ConfigError(f"a batch needs one {key} for all runs: {c.name} differs from {c0.name}")
        for key in ("model", "timestep_s", "integrator"):
            if getattr(c.plant, key) != getattr(c0.plant, key):
                raise ConfigError(f"a batch needs one plant.{key} for all runs: {c.name} differs from {c0.name}")


def run_batch(cases: list[CaseConfig], *, threads: int = 0, record: bool = False,
              progress=None, progress_every: int = 100) -> BatchResult:
    """Run ``cases`` (one case per simulation, differing only in what they draw) together.

    The runs are split into one shard per thread (``threads``; 0 = every core); each shard is a
    ``mujoco.batch.Batch`` on one thread with its own controller, so physics and control of one
    shard run while the other shard's do (both release the GIL).  Sharding changes no run's
    arithmetic.  ``progress(k, N)`` is called as the slowest shard passes tick k.
    """
    import os
    import threading

    wall0 = time.perf_counter()
    _check_compatible(cases)
    c0 = cases[0]
    B = len(cases)
    info = MODELS[c0.plant.model]
    n = len(info["joints"])
    t = np.arange(c0.n_steps) * c0.control_period_s
    N = len(t)
    # per run, in the order run_case draws: plant parameters, then noise, then disturbance
    models, scales, noise_q, noise_dq, dist = [], [], [], [], []
    t0 = time.perf_counter()
    for case in cases:
        rng = np.random.default_rng(case.seed)
        opts = uncertainty.perturbed_plant(case.plant, case.uncertainty, rng)
        models.append(_lean(build_spec(opts).compile()))
        scales.append(opts.mass_scale)
        nq, nd = uncertainty.measurement_noise(case.uncertainty, N, n, rng)
        noise_q.append(nq if case.uncertainty.noise_q_rad else None)
        noise_dq.append(nd if case.uncertainty.noise_dq_rad_s else None)
        d = uncertainty.disturbance_nm(case.uncertainty, t, n, rng)
        dist.append(d if case.uncertainty.disturbance != "none" else None)
    build_s = time.perf_counter() - t0
    n_shards = max(1, min(B, threads or os.cpu_count() or 1))
    bounds = np.linspace(0, B, n_shards + 1).round().astype(int)
    ticks = [0] * n_shards
    shards = [_Shard(cases[i0:i1], models[i0:i1], noise_q[i0:i1], noise_dq[i0:i1], dist[i0:i1],
                     t, record) for i0, i1 in zip(bounds[:-1], bounds[1:])]
    errors = []

    def work(j):
        try:
            def tick(k):
                ticks[j] = k
            shards[j].run(tick, progress_every)
        except BaseException as exc:           # re-raised in the caller's thread
            errors.append(exc)

    workers = [threading.Thread(target=work, args=(j,), daemon=True) for j in range(n_shards)]
    for w in workers:
        w.start()
    while any(w.is_alive() for w in workers):
        for w in workers:
            w.join(timeout=0.2)
        if progress is not None:
            progress(min(ticks), N)
    if errors:
        raise errors[0]
    cat = lambda name: np.concatenate([getattr(sh, name) for sh in shards])   # noqa: E731
    metrics = {k: np.concatenate([sh.metrics[k] for sh in shards]) for k in shards[0].metrics}
    res = BatchResult(list(cases), np.array(scales), metrics, cat("ok"), cat("failed_at"),
                      wall_s=time.perf_counter() - wall0, steps=N,
                      q_rad=cat("rec_q") if record else None, tau_cmd_nm=cat("rec_tau") if record else None)
    res.timings = {"build_models_s": build_s, "shards": n_shards,
                   "controller_s_per_shard": [sh.ctrl_s for sh in shards],
                   "physics_s_per_shard": [sh.phys_s for sh in shards],
                   "loop_s_per_shard": [sh.loop_s for sh in shards]}
    return res


class _Shard:
    """A part of a batch on one thread: its own Batch (one thread), controller and accumulators."""

    def __init__(self, cases, models, noise_q, noise_dq, dist, t, record):
        c0 = cases[0]
        self.cases, self.t = cases, t
        B, N = len(cases), len(t)
        plant = Plant(c0.plant, c0.control_period_s)     # names, timing and limits (shared)
        self.plant = plant
        n = plant.n_joints
        belief = make_belief(c0.plant, c0.belief)
        ctx = Context(belief, n, plant.control_period_s, plant.torque_limit_nm)
        self.ctrl = make_controller(c0.controller, c0.controller_params, ctx)
        self.ctrl.parallel = False                         # the shards are the parallelism
        self.q_des, self.dq_des, self.ddq_des = references.sample(c0.reference, t, n)
        self.tip = tip_function(c0)
        self.tip_des = self.tip(self.q_des)
        self.q0, self.dq0 = initial_state(c0, self.q_des, self.dq_des)
        self.batch = mjbatch.Batch(models[0], B, 1)
        _expand_differences(self.batch, models)
        self.gains = np.array([1.0 + c.uncertainty.input_gain_error for c in cases])[:, None]
        zeros = np.zeros((N, n))
        stack = lambda xs: (np.stack([x if x is not None else zeros for x in xs], axis=1)  # noqa: E731
                            if any(x is not None for x in xs) else None)
        self.NQ, self.ND, self.D = stack(noise_q), stack(noise_dq), stack(dist)
        self.record = record
        self.rec_q = np.full((B, N, n), np.nan) if record else None
        self.rec_tau = np.full((B, N, n), np.nan) if record else None
        self.ctrl_s = self.phys_s = self.loop_s = 0.0

    def run(self, tick, every):
        l0 = time.perf_counter()
        c0, plant, ctrl, batch, t = self.cases[0], self.plant, self.ctrl, self.batch, self.t
        B, N, n = len(self.cases), len(t), plant.n_joints
        q_des, tip_des, tip = self.q_des, self.tip_des, self.tip
        # the reference of tick k for every run: views, no copies
        refs = [np.broadcast_to(r[:, None], (N, B, n)) for r in (self.q_des, self.dq_des, self.ddq_des)]
        batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, qvel = batch.bind("qpos"), batch.bind("qvel")
        ctrl_in, qfrc = batch.bind("ctrl"), batch.bind("qfrc_applied")
        qadr, dadr, aid = plant.q_index, plant.dq_index, plant._aid
        qpos[:, qadr] = self.q0
        qvel[:, dadr] = self.dq0
        ctrl.reset(B)
        # accumulators, per run: sum e^2 and max |e| per joint; sum |e|, sum t|e|, sum tau^2,
        # saturated samples, sum |p - p_d|^2, ticks
        sum_e2 = np.zeros((B, n))
        max_abs = np.zeros((B, n))
        acc = np.zeros((B, 6))
        ok = np.ones(B, dtype=bool)
        failed_at = np.full(B, np.nan)
        qm = np.empty((B, n))
        dqm = np.empty((B, n))
        applied = np.empty((B, n))
        lim = plant.torque_limit_nm
        dt = plant.control_period_s
        max_speed = np.array([c.plant.max_joint_speed_rad_s for c in self.cases])
        for k in range(N):
            q = qpos[:, qadr]
            dq = qvel[:, dadr]
            if self.NQ is not None:
                q_in = np.add(q, self.NQ[k], out=qm)
            else:
                q_in = q
            if self.ND is not None:
                dq_in = np.add(dq, self.ND[k], out=dqm)
            else:
                dq_in = dq
            c_0 = time.perf_counter()
            tau = ctrl(q_in, dq_in, refs[0][k], refs[1][k], refs[2][k])
            self.ctrl_s += time.perf_counter() - c_0
            np.multiply(tau, self.gains, out=applied)
            _accumulate(q, q_des[k], tau, tip(q), tip_des[k], t[k], lim, ok, sum_e2, max_abs, acc)
            if self.record:
                self.rec_q[:, k] = q
                self.rec_tau[:, k] = tau
            ctrl_in[:, aid] = applied
            if self.D is not None:
                qfrc[:, dadr] = self.D[k]
            p_0 = time.perf_counter()
            batch.step(None if ok.all() else np.flatnonzero(ok), nstep=plant.n_substeps)
            self.phys_s += time.perf_counter() - p_0
            bad = ok & ~(np.abs(qvel[:, dadr]).max(axis=1) <= max_speed)
            if bad.any():
                ok &= ~bad
                failed_at[bad] = (k + 1) * dt
            if (k + 1) % every == 0 or k + 1 == N:
                tick(k + 1)
        sum_abs, sum_t_abs, sum_tau2, n_sat, sum_cart2, ticks_done = acc.T
        m_ticks = np.maximum(ticks_done, 1)
        metrics = {
            "rms_rad": np.sqrt(sum_e2.sum(axis=1) / (m_ticks * n)),
            "max_abs_error_rad": max_abs.max(axis=1),
            "iae_rad_s": sum_abs * dt,
            "itae_rad_s2": sum_t_abs * dt,
            "control_energy_nm2_s": sum_tau2 * dt,
            "saturation_fraction": n_sat / (m_ticks * n),
            "cartesian_rms_m": np.sqrt(sum_cart2 / m_ticks / 3.0),
            "rms_per_joint_rad": np.sqrt(sum_e2 / m_ticks[:, None]),
        }
        for v in metrics.values():
            v[~ok] = np.nan
        self.metrics, self.ok, self.failed_at = metrics, ok, failed_at
        self.loop_s = time.perf_counter() - l0


def _lean(model: mujoco.MjModel) -> mujoco.MjModel:
    """The model with MuJoCo's work that cannot change its motion switched off (exact).

    Energy is a diagnostic computed after the dynamics; the constraint stage is skipped only when
    the model has nothing it could act on (no contacts, equalities, limits or dry friction).
    """
    model.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    no_contacts = bool(model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT) or model.ngeom == 0
    if (no_contacts and model.neq == 0 and not model.jnt_limited.any() and not model.tendon_limited.any()
            and not model.dof_frictionloss.any() and not model.tendon_frictionloss.any()):
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return model


#: derived model fields that stepping never reads: for drawing, and (with the constraint stage off)
#: the constraint solver's and compile-time constants.  Expanding a field costs every simulation
#: every call (measured: 7.3 vs 5.9 us a step here), so these stay shared; the batch-equals-single
#: test checks that the runs are unchanged.
_NOT_READ_WHEN_STEPPING = frozenset({"light_poscom0", "light_pos0", "light_dir0", "cam_poscom0", "cam_pos0",
                                     "cam_mat0"})
_NOT_READ_WITHOUT_CONSTRAINTS = frozenset({"body_invweight0", "dof_invweight0", "actuator_acc0", "dof_M0",
                                           "tendon_invweight0"})


def _expand_differences(batch: mjbatch.Batch, models: list) -> list[str]:
    """Give each simulation the fields in which its compiled model differs from the first.

    The fields that differ are found by comparing the models (masses, inertias and what MuJoCo
    derives from them); each simulation then gets exactly its own model's values of every such
    field that stepping reads, so it steps as its own model would.  Returns the expanded fields.
    """
    m0 = models[0]
    skip = set(_NOT_READ_WHEN_STEPPING)
    if m0.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT:
        skip |= _NOT_READ_WITHOUT_CONSTRAINTS
    fields = []
    for name in sorted(mjbatch.MODEL_FIELDS - skip):
        if name.startswith("opt."):
            v0 = getattr(m0.opt, name[4:])
            if any(np.any(np.asarray(getattr(m.opt, name[4:])) != np.asarray(v0)) for m in models[1:]):
                fields.append(name)
            continue
        v0 = getattr(m0, name)
        if not isinstance(v0, np.ndarray) or v0.size == 0:
            continue
        values = np.stack([getattr(m, name) for m in models])        # one comparison per field
        same = values == v0
        if v0.dtype.kind == "f":
            same |= np.isnan(values) & np.isnan(v0)
        if not same.all():
            fields.append(name)
    for name in fields:
        rows = batch.expand(name)
        for i, m in enumerate(models):
            rows[i] = getattr(m.opt, name[4:]) if name.startswith("opt.") else getattr(m, name)
    return fields


@numba.njit(cache=True, nogil=True)
def _accumulate(q, q_des, tau, tip, tip_des, t_s, lim, ok, sum_e2, max_abs, acc):
    """Add tick t_s of every live run to its metric sums (see :data:`RUN_METRICS`)."""
    B, n = q.shape
    for r in range(B):
        if not ok[r]:
            continue
        s_abs = 0.0
        for i in range(n):
            e = q[r, i] - q_des[i]
            sum_e2[r, i] += e * e
            a = abs(e)
            if a > max_abs[r, i]:
                max_abs[r, i] = a
            s_abs += a
            acc[r, 2] += tau[r, i] * tau[r, i]
            if abs(tau[r, i]) >= lim[i] * (1 - 1e-12):
                acc[r, 3] += 1.0
        acc[r, 0] += s_abs
        acc[r, 1] += t_s * s_abs
        for j in range(tip.shape[1]):
            d = tip[r, j] - tip_des[j]
            acc[r, 4] += d * d
        acc[r, 5] += 1.0


# --- a study from an experiment file --------------------------------------------------------

def study_cases(exp: Experiment, mc: MonteCarloConfig) -> list[CaseConfig]:
    """The cases of a study: the template case with run seeds (and names) of runs 0..N-1."""
    if mc.case:
        matches = [c for c in exp.cases if c.name == mc.case]
        if not matches:
            raise ConfigError(f"{exp.path}: montecarlo.case = {mc.case!r} is not a case; allowed: "
                              + ", ".join(repr(c.name) for c in exp.cases))
        template = matches[0]
    else:
        template = exp.cases[0]
    u = template.uncertainty
    if not (u.param_spread or u.disturbance_spread or u.noise_q_rad or u.noise_dq_rad_s):
        raise ConfigError(f"{exp.path}: case {template.name!r} draws nothing: set uncertainty.param_spread, "
                          "disturbance_spread or encoder noise for a Monte Carlo study")
    return [dataclasses.replace(template, name=f"{template.name}#{k}", seed=run_seed(mc.seed, k))
            for k in range(mc.runs)]


PERCENTILES = (5, 25, 50, 75, 95)


def summarize(exp: Experiment, mc: MonteCarloConfig, res: BatchResult) -> dict:
    """The study's summary.json: config, timing, percentiles per metric and every run."""
    c0 = res.cases[0]
    pct = {}
    for key in RUN_METRICS:
        v = res.metrics[key][res.ok]
        pct[key] = ({f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
                    | {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
                    if len(v) else None)
    sim_s = res.steps * c0.control_period_s
    runs = []
    for i, case in enumerate(res.cases):
        runs.append({"run": i, "seed": case.seed, "ok": bool(res.ok[i]),
                     "failed_at_s": None if np.isnan(res.failed_at_s[i]) else float(res.failed_at_s[i]),
                     "link_scales": res.link_scales[i].tolist(),
                     "metrics": {k: (None if np.isnan(res.metrics[k][i]) else float(res.metrics[k][i]))
                                 for k in RUN_METRICS}
                     | {"rms_per_joint_rad": res.metrics["rms_per_joint_rad"][i].tolist()}})
    return {
        "experiment": exp.name,
        "description": exp.description,
        "montecarlo": to_dict(mc) | {
            "template_case": c0.name.split("#")[0],
            "sim_seconds_each": sim_s,
            "wall_seconds": res.wall_s,
            "env_steps_per_s": len(res.cases) * res.steps / res.wall_s,
            "failed": int((~res.ok).sum()),
            "peak_rss_mb": peak_rss_mb(),
            "timings_s": res.timings,
        },
        "metric_units": RUN_METRICS,
        "percentiles": pct,
        "template_config": to_dict(dataclasses.replace(c0, name=c0.name.split("#")[0])),
        "runs": runs,
    }


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_study(exp: Experiment, mc: MonteCarloConfig, out_root: Path = Path("runs"),
              progress=None) -> tuple[BatchResult, dict]:
    """Run a study; write summary.json, runs.csv and a histogram under ``<out_root>/<name>/``."""
    cases = study_cases(exp, mc)
    res = run_batch(cases, threads=mc.threads, progress=progress)
    summary = summarize(exp, mc, res)
    out = Path(out_root) / exp.name
    out.mkdir(parents=True, exist_ok=True)
    summary["files"] = {"summary": str(out / "summary.json"), "runs_csv": str(out / "runs.csv"),
                        "histogram": str(out / "histogram.png")}
    _write_csv(res, out / "runs.csv")
    _histogram(res, out / "histogram.png", f"{exp.name}: {len(cases)} runs of {summary['montecarlo']['template_case']}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return res, summary


def _write_csv(res: BatchResult, path: Path) -> None:
    n = res.metrics["rms_per_joint_rad"].shape[1]
    head = (["run", "seed", "ok", "failed_at_s"] + [f"link{j + 1}_scale" for j in range(res.link_scales.shape[1])]
            + list(RUN_METRICS) + [f"rms_joint{j + 1}_rad" for j in range(n)])
    lines = [",".join(head)]
    for i, case in enumerate(res.cases):
        row = [str(i), str(case.seed), str(bool(res.ok[i])), repr(float(res.failed_at_s[i]))]
        row += [repr(float(x)) for x in res.link_scales[i]]
        row += [repr(float(res.metrics[k][i])) for k in RUN_METRICS]
        row += [repr(float(x)) for x in res.metrics["rms_per_joint_rad"][i]]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")


def _histogram(res: BatchResult, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, key, label in ((axes[0], "rms_rad", "joint RMS error (rad)"),
                           (axes[1], "max_abs_error_rad", "max |e| (rad)")):
        v = res.metrics[key][res.ok]
        ax.hist(v, bins=40, color="#4c72b0")
        for p in (5, 50, 95):
            if len(v):
                x = np.percentile(v, p)
                ax.axvline(x, color="k", ls="--" if p != 50 else "-", lw=0.8)
                ax.text(x, ax.get_ylim()[1] * 0.95, f"p{p}", rotation=90, va="top", ha="right", fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 3))
    fig.suptitle(title + (f" ({int((~res.ok).sum())} diverged)" if not res.ok.all() else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["MonteCarloConfig", "BatchResult", "run_batch", "run_seed", "study_cases", "run_study",
           "summarize", "safe_name"]
