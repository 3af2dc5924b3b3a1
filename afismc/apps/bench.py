"""``make bench``: the speed figures of issue #6, measured on this machine.

Writes ``bench/results.json`` (a contract: the keys below are never renamed) and
``bench/results.md`` (the same, for people, with a profile of the control loop):

* ``fis``: the thesis's FIS-2 (2 inputs, 25 rules, 2 outputs) per call, ours (the public
  ``FuzzySystem.__call__`` on one input pair) vs scikit-fuzzy's ``ControlSystemSimulation.compute``
  on the same inputs; ``max_abs_diff`` the largest difference of the outputs.
* ``step``: one AFISMC control step on the planar plant (the whole ``run_case`` of a 10 s ramp
  without logs, divided by its steps: measure, control, record, physics) vs a bare
  ``mujoco.mj_step`` called from Python on the same model (same integrator and timestep), measured
  alternately in this one process; ``with_logging_us`` the same run writing its MCAP and Rerun
  recording.
* ``montecarlo``: ``afismc montecarlo experiments/montecarlo.toml`` (1000 runs of 10 s at 1 kHz)
  in a fresh process, so that its peak memory is its own.

Timings are medians of repeats; the machine is shared and noisy, so each figure says how many.
"""

from __future__ import annotations

import cProfile
import dataclasses
import datetime
import io
import json
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from afismc import __version__
from afismc.controllers import fuzzy
from afismc.errors import ConfigError
from afismc.experiment import default_sinks, load_experiment
from afismc.files import write_text
from afismc.logs.runinfo import provenance
from afismc.shipped import checkout_root, experiments_dir, models_dir
from afismc.signals import DQ_RAD_S, Q_RAD, TAU_APPLIED_NM, TAU_CMD_NM
from afismc.sim.plant import Plant
from afismc.sim.simulate import run_case

GOALS = {"fis_speedup_min": 500.0, "fis_max_abs_diff": 1e-9, "ratio_to_mj_step_max": 4.0,
         "ratio_with_logging_max": 5.0, "robot_ratio_max": 1.5,
         "montecarlo_wall_seconds_max": 60.0, "montecarlo_peak_rss_mb_max": 2048.0}

#: the source tree this package is imported from: a checkout, or the folder holding the installed package
ROOT = Path(__file__).resolve().parents[2]


def _experiment(tree: Path, name: str) -> Path:
    """``experiments/<name>.toml`` of ``tree``: a checkout's top level, or inside an installed package."""
    top = tree / "experiments" / f"{name}.toml"
    return top if top.exists() else tree / "afismc" / "experiments" / f"{name}.toml"


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_fis(n_inputs: int = 200, repeats: int = 5) -> dict:
    from skfuzzy import control as ctrl

    system = fuzzy.fis2()
    cs, ins, outs = fuzzy.to_skfuzzy(system)
    sim = ctrl.ControlSystemSimulation(cs)
    rng = np.random.default_rng(0)
    u = system.input_universes[0]
    X = rng.uniform(u.lo, u.hi, (n_inputs, 2))
    ref = np.empty((n_inputs, 2))
    t0 = time.perf_counter()
    for k, (e, de) in enumerate(X):
        sim.input[ins[0]] = e
        sim.input[ins[1]] = de
        sim.compute()
        ref[k] = [sim.output[outs[0]], sim.output[outs[1]]]
    sk_us = (time.perf_counter() - t0) / n_inputs * 1e6
    cols = [np.array(x) for x in X]
    ours = np.array([system(cols[k][0], cols[k][1]) for k in range(n_inputs)])   # warm (compiles)
    pairs = [(np.array(e), np.array(de)) for e, de in X]

    def calls():
        for e, de in pairs:
            system(e, de)

    ours_us = _median_time(calls, repeats) / n_inputs * 1e6
    out1 = np.empty((1, 2))
    one = [(np.array([e]), np.array([de])) for e, de in X]

    def into():
        for e, de in one:
            system.evaluate_into(e, de, out1)

    into_us = _median_time(into, repeats) / n_inputs * 1e6
    E = rng.uniform(u.lo, u.hi, 3000)
    D = rng.uniform(u.lo, u.hi, 3000)
    outb = np.empty((3000, 2))
    system.evaluate_into(E, D, outb)
    batch_us = _median_time(lambda: system.evaluate_into(E, D, outb), repeats) / 3000 * 1e6
    return {
        "speedup": sk_us / ours_us,
        "max_abs_diff": float(np.abs(ours - ref).max()),
        "skfuzzy_us": sk_us,
        "ours_us": ours_us,
        "inputs": n_inputs,
        "ours_evaluate_into_us": into_us,
        "ours_batch_us_per_evaluation": batch_us,
        "speedup_evaluate_into": sk_us / into_us,
        "system": "FIS-2: 2 inputs x 5 sets, 25 rules, 2 outputs (Kp, Ki), 241-point universes",
    }


def _ramp_case(duration_s: float):
    exp = load_experiment(experiments_dir() / "ramp.toml")
    case = next(c for c in exp.cases if c.controller == "afismc")
    return exp, dataclasses.replace(case, duration_s=duration_s)


def bench_step(duration_s: float = 10.0, repeats: int = 5) -> tuple[dict, str]:
    exp, case = _ramp_case(duration_s)
    plant = Plant(case.plant, case.control_period_s)
    m, d = plant.model, plant.data
    n_bare = 5000

    def bare():
        plant.reset(np.array([0.0, 0.3, -0.3]), np.array([0.1, 0.1, 0.1]))
        for _ in range(n_bare):
            mujoco.mj_step(m, d)

    def bare_c():
        plant.reset(np.array([0.0, 0.3, -0.3]), np.array([0.1, 0.1, 0.1]))
        mujoco.mj_step(m, d, n_bare)

    N = case.n_steps
    bare_t, bare_c_t, loop_t, log_t = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        warm = dataclasses.replace(case, duration_s=0.1)           # compile, open Rerun, build schemas
        run_case(warm, sinks=tuple(default_sinks(exp, warm, Path(tmp))))
        for r in range(repeats):                                  # interleaved: drift hits all alike
            bare_t.append(_median_time(bare, 1) / n_bare)
            bare_c_t.append(_median_time(bare_c, 1) / n_bare)
            loop_t.append(_median_time(lambda: run_case(case), 1) / N)
            sinks = default_sinks(exp, case, Path(tmp))
            log_t.append(_median_time(lambda: run_case(case, sinks=tuple(sinks)), 1) / N)
    prof = cProfile.Profile()
    short = dataclasses.replace(case, duration_s=min(2.0, duration_s))
    prof.enable()
    run_case(short)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(14)
    mj_us = float(np.median(bare_t)) * 1e6
    loop_us = float(np.median(loop_t)) * 1e6
    log_us = float(np.median(log_t)) * 1e6
    return {
        "ratio_to_mj_step": loop_us / mj_us,
        "mj_step_us": mj_us,
        "closed_loop_us": loop_us,
        "with_logging_us": log_us,
        "ratio_with_logging": log_us / mj_us,
        "mj_step_c_loop_us": float(np.median(bare_c_t)) * 1e6,
        "ratio_to_mj_step_c_loop": loop_us / (float(np.median(bare_c_t)) * 1e6),
        "integrator": mujoco.mjtIntegrator(m.opt.integrator).name,
        "timestep_s": float(m.opt.timestep),
        "run": f"ramp AFISMC, {duration_s:g} s, {N} steps, median of {repeats} repeats each",
        "closed_loop_us_all": [x * 1e6 for x in loop_t],
        "with_logging_us_all": [x * 1e6 for x in log_t],
        "mj_step_us_all": [x * 1e6 for x in bare_t],
    }, buf.getvalue()


#: the robots ``make bench`` times: name -> (plant table, belief, q0_rad of the sine reference)
ROBOT_CASES: dict[str, tuple[dict, str, list[float]]] = {
    "planar3": ({"model": "planar3"}, "corrected", [0.0, 0.3, -0.3]),
    "puma560_wrist_welded": ({"model": "puma560", "weld": ["j4", "j5", "j6"], "weld_rad": [0.0, 0.0, 0.0]},
                             "nominal", [0.0, -0.7854, 1.5708]),
    "puma560_joints_1_3_welded": ({"model": "puma560", "weld": ["j1", "j2", "j3"],
                                   "weld_rad": [0.0, -0.7853981633974483, 1.5707963267948966]},
                                  "nominal", [0.0, 0.0, 0.0]),
    "puma560": ({"model": "puma560"}, "nominal", [0.0, -0.7854, 1.5708, 0.0, 0.0, 0.0]),
    "menagerie_ur5e": ({"mjcf": str(models_dir() / "menagerie_ur5e" / "ur5e.xml"), "tool_site": "attachment_site",
                        "timestep_s": 0.001}, "mujoco",
             [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]),
}


def _robot_case(plant: dict, belief: str, q0: list, duration_s: float):
    from afismc.sim.case import case_from_dict

    return case_from_dict({}, {"name": "bench", "controller": "afismc", "belief": belief, "plant": plant,
                               "duration_s": duration_s,
                               "reference": {"kind": "sine", "q0_rad": q0, "amplitude_rad": [0.2],
                                             "frequency_hz": [0.25]}}, "bench")


def _replay(plant, ctrl_per_step: np.ndarray, state0: np.ndarray, data) -> np.ndarray:
    """The physics alone: ``ctrl_per_step`` (one row of ``ctrl`` per physics step) replayed from
    ``state0`` by :func:`mujoco.rollout.rollout` (MuJoCo's own C loop over ``mj_step``); its states
    (1, steps, nstate)."""
    from mujoco import rollout

    return rollout.rollout(plant.model, data, state0[None], ctrl_per_step[None])[0]


def tick_and_replay(case, repeats: int) -> dict:
    """The study-mode tick of ``case`` (:meth:`afismc.sim.simulate.Run.advance` over the whole run,
    no assembly, recording or metrics' final pass) against the compiled ``mj_step`` loop replaying
    *that run's own* applied torques from its initial state (so the physics is the same: the same
    contacts and constraints as the tracked run, not a falling arm), both in CPU time of this thread,
    interleaved, MuJoCo's callbacks off in both; median and minimum over ``repeats``, µs a tick."""
    from afismc.robots.mjc import callbacks_off
    from afismc.sim.case import assemble
    from afismc.sim.simulate import Run

    def fresh(record: bool) -> Run:
        return Run(assemble(case), record=record, online=not record)

    run = fresh(True)
    plant = run.a.plant
    state0 = np.empty(mujoco.mj_stateSize(plant.model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(plant.model, plant.data, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    run.advance(run.n_steps)
    applied = run.signals()[TAU_APPLIED_NM]
    ctrl = np.zeros((run.n_steps * plant.n_substeps, plant.model.nu))
    ctrl[:, plant.actuator_ids] = np.repeat(applied, plant.n_substeps, axis=0)
    data = mujoco.MjData(plant.model)
    tick_s, replay_s = [], []
    with callbacks_off():
        states = _replay(plant, ctrl, state0, data)                 # warm, and the check below
    nq = plant.model.nq
    matches = bool(np.array_equal(states[0, -1, 1:1 + nq], plant.data.qpos))      # state = (time, qpos, ...)
    with callbacks_off():
        for _ in range(repeats):
            r = fresh(False)
            t0 = time.thread_time()
            r.advance(r.n_steps)
            tick_s.append((time.thread_time() - t0) / r.n_steps)
            t0 = time.thread_time()
            _replay(plant, ctrl, state0, data)
            replay_s.append((time.thread_time() - t0) / r.n_steps)
    med, lo = float(np.median(tick_s)) * 1e6, float(np.min(tick_s)) * 1e6
    rmed, rlo = float(np.median(replay_s)) * 1e6, float(np.min(replay_s)) * 1e6
    return {"closed_loop_us": med, "closed_loop_us_min": lo, "mj_step_us": rmed, "mj_step_us_min": rlo,
            "ratio_to_mj_step": med / rmed, "ratio_min_to_min": lo / rlo, "substeps": plant.n_substeps,
            "ticks": run.n_steps, "repeats": repeats, "replay_matches": matches}


def bench_robots(duration_s: float = 5.0, repeats: int = 5, log=print) -> dict:
    """For every robot of :data:`ROBOT_CASES`, AFISMC's study-mode tick against the compiled
    ``mj_step`` loop replaying that run's own torques (:func:`tick_and_replay`); the PUMA arms also
    with ``belief = "mujoco"`` (the thesis's runs keep the analytic Newton-Euler belief).
    ``mj_step_us`` is the replay's time a tick (all its physics steps), ``ratio_to_mj_step`` the
    medians' ratio."""
    out = {}
    rows = [(name, plant, belief, q0) for name, (plant, belief, q0) in ROBOT_CASES.items()]
    rows += [(f"{name}_belief_mujoco", plant, "mujoco", q0) for name, (plant, belief, q0) in ROBOT_CASES.items()
             if name.startswith("puma560")]
    for name, plant_table, belief, q0 in rows:
        log(f"robots: {name} ({belief}) ...")
        case = _robot_case(plant_table, belief, q0, duration_s)
        plant = Plant(case.plant, case.control_period_s)
        m = plant.model
        run_case(dataclasses.replace(case, duration_s=0.1))          # compile
        out[name] = tick_and_replay(case, repeats) | {
            "belief": belief, "joints": plant.n_joints, "timestep_s": float(m.opt.timestep),
            "integrator": mujoco.mjtIntegrator(m.opt.integrator).name,
            "measured": "Run.advance (study mode) / mujoco.rollout of the run's own torques, CPU time per thread"}
    return out


#: the timing keys of a study's summary ("study": what run_plan measured)
TIMING_KEYS = ("wall_seconds", "chunks", "chunks_run", "chunks_resumed", "runs_resumed", "chunk_runs", "engine",
               "engine_startup_s")


def bench_montecarlo(runs: int, out_root: Path, tree: Path = ROOT, extra: tuple = ()) -> dict:
    """``afismc montecarlo experiments/montecarlo.toml`` of source tree ``tree`` in a fresh process."""
    cmd = [sys.executable, "-m", _module(tree, "cli"), "montecarlo", str(_experiment(tree, "montecarlo")),
           "--runs", str(runs), "--out", str(out_root), *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tree, env=_env(tree))
    wall_total = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    summary = json.loads((out_root / "montecarlo" / "summary.json").read_text())
    st = summary["study"]
    return {
        "runs": st["runs"],
        "sim_seconds_each": summary["montecarlo"]["sim_seconds_each"],
        "wall_seconds": st["wall_seconds"],
        "env_steps_per_s": st["env_steps_per_s"],
        "peak_rss_mb": st["peak_rss_mb"],
        "failed": st["failed"],
        "process_wall_seconds": wall_total,
        "timings_s": {k: st[k] for k in TIMING_KEYS if k in st},
        "rms_rad_percentiles": summary["percentiles"]["rms_rad"],
        "experiment": "experiments/montecarlo.toml",
    }


def bench_study(sizes: tuple[int, ...], ray_runs: int, log=print) -> tuple[dict, dict]:
    """(study, ray): the chunked study at each size (runs/s, peak MB, fresh processes), and the
    Ray engine against the local one on the same runs (wall with and without Ray's start-up)."""
    study = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            log(f"study: {n} runs of experiments/montecarlo.toml, chunked ...")
            m = bench_montecarlo(n, Path(tmp) / f"local{n}")
            study[str(n)] = {"runs": n, "wall_seconds": m["wall_seconds"], "runs_per_s": n / m["wall_seconds"],
                             "peak_rss_mb": m["peak_rss_mb"], "chunk_runs": m["timings_s"]["chunk_runs"],
                             "cpu_seconds_per_run_second": os.cpu_count() * m["wall_seconds"]
                             / (n * m["sim_seconds_each"])}
        if len(sizes) > 1:
            study["peak_ratio_largest_to_smallest"] = (study[str(sizes[-1])]["peak_rss_mb"]
                                                       / study[str(sizes[0])]["peak_rss_mb"])
        log(f"ray: {ray_runs} runs on a local Ray instance ...")
        local = bench_montecarlo(ray_runs, Path(tmp) / "ray-local")
        ray_m = bench_montecarlo(ray_runs, Path(tmp) / "ray", extra=("--engine", "ray"))
    startup = ray_m["timings_s"].get("engine_startup_s", 0.0)
    ray = {"runs": ray_runs, "local_wall_seconds": local["wall_seconds"],
           "ray_wall_seconds": ray_m["wall_seconds"], "ray_startup_seconds": startup,
           "ray_wall_without_startup_seconds": ray_m["wall_seconds"] - startup,
           "ray_process_wall_seconds": ray_m["process_wall_seconds"],
           "ray_over_local": (ray_m["wall_seconds"] - startup) / local["wall_seconds"],
           "ray_peak_rss_mb_driver": ray_m["peak_rss_mb"], "local_peak_rss_mb": local["peak_rss_mb"],
           "same_percentiles": ray_m["rms_rad_percentiles"] == local["rms_rad_percentiles"]}
    return study, ray


#: the study summary measured alone, in a fresh process: the Monte Carlo's plan at ``runs`` runs,
#: its summary columns read from a Parquet table of as many rows (made by :func:`_summary_table`)
_SUMMARY_SCRIPT = """
import dataclasses, json, sys, time
import pyarrow.parquet as pq
from afismc.experiment import load_experiment
from afismc.shipped import experiments_dir
from afismc.studies.study import peak_rss_mb, summarize, summary_columns
n, path = int(sys.argv[1]), sys.argv[2]
plan = dataclasses.replace(load_experiment(experiments_dir() / "montecarlo.toml").study, runs=n)
rss = peak_rss_mb
before = rss()
table = pq.read_table(path, columns=summary_columns(plan))
read = rss()
t0 = time.perf_counter()
out = summarize(plan, table, {"wall_seconds": 1.0, "chunks": 1, "chunks_run": 1})
wall = time.perf_counter() - t0
print(json.dumps({"runs": out["study"]["runs"], "summary_seconds": wall, "peak_rss_mb": rss(),
                  "peak_before_mb": before, "peak_after_read_mb": read, "table_mb": table.nbytes / 2 ** 20,
                  "p50_rms_rad": out["percentiles"]["rms_rad"]["p50"]}))
"""


def _summary_table(n: int, path: Path) -> None:
    """A study table of ``n`` runs of one cell for :func:`bench_summary` (the columns a summary
    reads, random metrics; a run of 10^6 rows is about 100 MB of Parquet)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from afismc.studies.study import RUN_METRICS, SUMMARY_RUNS_MAX

    rng = np.random.default_rng(0)
    cols = {"run": pa.array(np.arange(n, dtype=np.int64)), "cell": pa.array(np.zeros(n, dtype=np.int32)),
            "ok": pa.array(rng.random(n) > 1e-3)}
    for k in RUN_METRICS:
        cols[k] = pa.array(rng.lognormal(-10.0, 0.3, n))
    if n <= SUMMARY_RUNS_MAX:                   # a summary that lists its runs reads their columns too
        three = pa.list_(pa.float64())
        cols |= {"seed": pa.array(np.arange(n, dtype=np.int64)), "failed_at_s": pa.array(np.full(n, np.nan)),
                 "link_scales": pa.array([[1.0, 1.0, 1.0]] * n, type=three),
                 "rms_per_joint_rad": pa.array(rng.lognormal(-10.0, 0.3, (n, 3)).tolist(), type=three)}
    pq.write_table(pa.table(cols), path)


def bench_summary(sizes: tuple[int, ...] = (20_000, 100_000, 1_000_000), log=print) -> dict:
    """The study summary alone (``summarize`` over the columns it reads), at each size, in a fresh
    process: its wall seconds and the process's peak memory (MB) before and after it, so that what
    the summary adds per run is measured without simulating 10^6 runs (a 10^5-run Monte Carlo
    takes an hour here)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="afismc-summary-") as tmp:
        for n in sizes:
            log(f"summary: a study table of {n} runs ...")
            path = Path(tmp) / f"t{n}.parquet"
            _summary_table(n, path)
            proc = subprocess.run([sys.executable, "-c", _SUMMARY_SCRIPT, str(n), str(path)], capture_output=True,
                                  text=True, env=_env(ROOT))
            if proc.returncode != 0:
                raise RuntimeError(f"the summary of {n} runs failed:\n{proc.stderr[-2000:]}")
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            r["read_added_mb"] = r["peak_after_read_mb"] - r["peak_before_mb"]
            r["added_mb"] = r["peak_rss_mb"] - r["peak_after_read_mb"]          # by the summary itself
            r["added_bytes_per_run"] = r["added_mb"] * 2 ** 20 / n
            out[str(n)] = r
            path.unlink()
    return out


def _env(tree: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")


# both trees measured with MuJoCo's profiling timer off (afismc switches it off since it found that
# it costs 40 % of a step; an older tree does not, and its ratio would then compare unlike steps)
def _module(tree: Path, name: str) -> str:
    """``name``'s module in ``tree``'s own layout (afismc/apps/ after the package was grouped, the
    top of afismc/ before): a name the tree lacks would be found in this tree by the editable install."""
    return f"afismc.apps.{name}" if (tree / "afismc" / "apps" / f"{name}.py").exists() else f"afismc.{name}"


# both trees measured with MuJoCo's profiling timer off (afismc switches it off since it found that
# it costs 40 % of a step; an older tree does not, and its ratio would then compare unlike steps)
_STEP_SCRIPT = ("import json, sys, mujoco; mujoco.mj_resetCallbacks(); from {module} import bench_step; "
                "r, _ = bench_step(duration_s=float(sys.argv[1]), repeats=int(sys.argv[2])); print(json.dumps(r))")


def bench_step_in(tree: Path, duration_s: float, repeats: int) -> dict:
    """:func:`bench_step` of source tree ``tree``, in a fresh process (so both trees start alike)."""
    script = _STEP_SCRIPT.format(module=_module(tree, "bench"))
    proc = subprocess.run([sys.executable, "-c", script, str(duration_s), str(repeats)], cwd=tree,
                          env=_env(tree), capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"bench_step in {tree} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def ramp_run_in(tree: Path, repeats: int, warm_up: bool = True) -> float:
    """Wall seconds of ``afismc run experiments/ramp.toml`` (every output) from source tree
    ``tree``, median of ``repeats`` fresh processes, after one that warms its kernel cache."""
    cmd = [sys.executable, "-m", _module(tree, "cli"), "run", str(tree / "experiments" / "ramp.toml"), "--out"]
    walls = []
    for _ in range(repeats + (1 if warm_up else 0)):
        with tempfile.TemporaryDirectory(prefix="afismc-ramp-") as out:
            t0 = time.perf_counter()
            proc = subprocess.run(cmd + [out], cwd=tree, env=_env(tree), capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise RuntimeError(f"afismc run ramp in {tree} failed:\n{proc.stderr[-3000:]}")
    return float(np.median(walls[1:] if warm_up else walls))


def bench_against(commit: str, mc_runs: int, quick: bool, log=print) -> dict:
    """The step and Monte Carlo figures of an older commit beside this tree's, alternately in fresh
    processes on this machine in this run (old, new, old, new), so that drift hits both alike."""
    if checkout_root() is None:
        raise ConfigError(f"--against {commit!r}: afismc is installed here ({ROOT}), not a git checkout; "
                          "allowed: --against from a clone of the repository")
    found = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"],
                           capture_output=True, text=True)
    if found.returncode != 0:
        raise ConfigError(f"--against {commit!r}: not a commit of {ROOT}; allowed: a commit, tag or branch "
                          "(git log --oneline)")
    sha = found.stdout.strip()
    duration, repeats, runs = (0.5, 1, 8) if quick else (10.0, 5, mc_runs)
    out: dict = {"commit": sha, "step": {"old": [], "new": []}, "montecarlo": {"old": [], "new": []},
                 "ramp_run_s": {"old": [], "new": []}}
    with tempfile.TemporaryDirectory(prefix="afismc-bench-") as tmp:
        old = Path(tmp) / "old"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", sha], capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        for rnd in range(2):
            for side, tree in (("old", old), ("new", ROOT)):
                log(f"against {sha[:10]}: step, {side} ({rnd + 1}/2) ...")
                out["step"][side].append(bench_step_in(tree, duration, repeats))
        for rnd in range(2):                  # (the step's run warmed each tree's kernel cache)
            for side, tree in (("old", old), ("new", ROOT)):
                log(f"against {sha[:10]}: a warm afismc run ramp, {side} ({rnd + 1}/2) ...")
                out["ramp_run_s"][side].append(ramp_run_in(tree, 1 if quick else 3, warm_up=not quick))
        for rnd in range(2):
            for side, tree in (("old", old), ("new", ROOT)):
                log(f"against {sha[:10]}: montecarlo {runs} runs, {side} ({rnd + 1}/2) ...")
                with tempfile.TemporaryDirectory() as runs_dir:
                    out["montecarlo"][side].append(bench_montecarlo(runs, Path(runs_dir), tree))
    med = lambda xs, key: float(np.median([x[key] for x in xs]))     # noqa: E731
    out["step_ratio_old"] = med(out["step"]["old"], "ratio_to_mj_step")
    out["step_ratio_new"] = med(out["step"]["new"], "ratio_to_mj_step")
    out["montecarlo_wall_s_old"] = med(out["montecarlo"]["old"], "wall_seconds")
    out["montecarlo_wall_s_new"] = med(out["montecarlo"]["new"], "wall_seconds")
    out["montecarlo_peak_mb_old"] = med(out["montecarlo"]["old"], "peak_rss_mb")
    out["montecarlo_peak_mb_new"] = med(out["montecarlo"]["new"], "peak_rss_mb")
    out["step_new_over_old"] = out["step_ratio_new"] / out["step_ratio_old"]
    # the closed loop alone: both trees call the same MuJoCo, and a ratio also carries the noise of
    # its bare mj_step samples (here they have moved 2x between repeats of one run)
    out["step_us_old"] = med(out["step"]["old"], "closed_loop_us")
    out["step_us_new"] = med(out["step"]["new"], "closed_loop_us")
    out["step_us_new_over_old"] = out["step_us_new"] / out["step_us_old"]
    out["montecarlo_new_over_old"] = out["montecarlo_wall_s_new"] / out["montecarlo_wall_s_old"]
    out["ramp_run_s_old"] = float(np.median(out["ramp_run_s"]["old"]))
    out["ramp_run_s_new"] = float(np.median(out["ramp_run_s"]["new"]))
    return out


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gb = int(line.split()[1]) / 1024**2
    except OSError:
        pass
    import numba

    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem_gb, "numba": numba.__version__,
            "numba_threading_layer": getattr(numba.config, "THREADING_LAYER", "unknown"),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            **provenance()}


def bench_peer(afismc_tick_us: float, duration_s: float = 0.5) -> dict:
    """One AFISMC tick as a user would write it without afismc (:mod:`afismc.apps.peer`) against the
    compiled tick's time (``afismc_tick_us``, from :func:`bench_step`), on the ramp case; the two
    give the same torques (checked here over the peer's run)."""
    from afismc.apps.peer import peer_run

    _, case = _ramp_case(duration_s)
    ticks = case.n_steps
    tau, per_tick_s = peer_run(case, ticks)
    diff = float(np.abs(tau - run_case(case).signals[TAU_CMD_NM][:ticks]).max())
    if diff > 1e-6:
        raise AssertionError(f"the peer's torques differ from the compiled tick's by {diff:.3g} N m")
    return {"peer_tick_us": per_tick_s * 1e6, "afismc_tick_us": afismc_tick_us,
            "ratio": per_tick_s * 1e6 / afismc_tick_us, "ticks": ticks, "max_abs_torque_diff_nm": diff,
            "peer": "a Python loop over mujoco.mj_step, scikit-fuzzy ControlSystemSimulation for FIS-1 and FIS-2 "
                    "(per joint and tick), the analytic model in numpy (afismc/apps/peer.py)"}


def bench_peers(afismc_us: dict[str, float], fuzzy_peer: dict, duration_s: float = 0.5) -> dict:
    """The peers a user would really write (:mod:`afismc.apps.peer`), each in CPU µs per simulated
    ms and as ``ratio`` = its cost / afismc's for the same law on the same case (``afismc_us``: the
    study-mode tick of ISMC and AFISMC on the ramp, µs); the scikit-fuzzy AFISMC peer beside them.
    The numpy loops' torques are checked against afismc's ISMC (1e-9 N m); the continuous-time
    peers integrate another loop (no zero-order hold), so only their final angles are compared."""
    from afismc.apps import peer

    exp = load_experiment(experiments_dir() / "ramp.toml")
    case = dataclasses.replace(next(c for c in exp.cases if c.controller == "ismc"), duration_s=duration_s)
    ticks, ms_per_tick = case.n_steps, case.control_period_s * 1e3
    ref = run_case(case)
    want = ref.signals[TAU_CMD_NM][:ticks]
    out: dict = {}
    for belief, label in (("analytic", "numpy ISMC, analytic model, Python loop over mj_step"),
                          ("mujoco", "numpy ISMC, belief from mj_forward/mj_fullM, Python loop over mj_step")):
        tau, per_tick = peer.numpy_ismc_run(case, ticks, belief)
        diff = float(np.abs(tau - want).max())
        if diff > 1e-9:
            raise AssertionError(f"peer {label!r}: torques differ from afismc's ISMC by {diff:.3g} N m")
        out[label] = {"us_per_sim_ms": per_tick * 1e6 / ms_per_tick, "law": "ismc", "max_abs_torque_diff_nm": diff}
    for label, fn in (("scipy solve_ivp RK45, continuous-time ISMC on the analytic model", peer.solve_ivp_run),
                      ("python-control input_output_response, continuous-time ISMC", peer.python_control_run)):
        try:
            x, per_ms = fn(case, duration_s)
        except ImportError as exc:                     # python-control is a dev dependency
            out[label] = {"us_per_sim_ms": None, "law": "ismc", "skipped": str(exc)}
            continue
        out[label] = {"us_per_sim_ms": per_ms * 1e6, "law": "ismc",
                      "final_angle_diff_rad": float(np.abs(x[:3] - ref.signals[Q_RAD][-1]).max())}
    out["scikit-fuzzy ControlSystemSimulation AFISMC, analytic model, Python loop over mj_step"] = {
        "us_per_sim_ms": fuzzy_peer["peer_tick_us"] / ms_per_tick, "law": "afismc"}
    for v in out.values():
        if v["us_per_sim_ms"] is not None:
            v["afismc_us_per_sim_ms"] = afismc_us[v["law"]] / ms_per_tick
            v["ratio"] = v["us_per_sim_ms"] / v["afismc_us_per_sim_ms"]
    return out


def ramp_ticks(duration_s: float, repeats: int) -> dict[str, float]:
    """afismc's study-mode tick (µs, :func:`tick_and_replay`'s median) of ISMC and AFISMC on the ramp."""
    exp = load_experiment(experiments_dir() / "ramp.toml")
    out = {}
    for law in ("ismc", "afismc"):
        case = dataclasses.replace(next(c for c in exp.cases if c.controller == law), duration_s=duration_s)
        run_case(dataclasses.replace(case, duration_s=0.01))                 # compile
        out[law] = tick_and_replay(case, repeats)["closed_loop_us"]
    return out


_FIRST_TICK = ("import time; t0 = time.perf_counter(); import dataclasses; from pathlib import Path; "
               "from afismc.experiment import load_experiment; from afismc.shipped import experiments_dir; "
               "from afismc.sim.simulate import run_case; "
               "c = load_experiment(experiments_dir() / 'ramp.toml').cases[0]; "
               "run_case(dataclasses.replace(c, duration_s=c.control_period_s)); "
               "print(time.perf_counter() - t0)")


def bench_startup(repeats: int = 3) -> dict:
    """Start-up, wall seconds (median of ``repeats``, fresh processes): ``afismc --help``; a process
    that imports afismc and runs one tick of the ramp's AFISMC, with the kernel cache warm and with an
    empty one (``AFISMC_CACHE_DIR``: cold, everything compiled); a warm ``afismc run
    experiments/ramp.toml`` (3 cases of 10 s, every output: MCAP, Rerun, figures, summary)."""
    def wall(cmd, env=None, cwd=None):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
        return time.perf_counter() - t0

    med = lambda xs: float(np.median(xs))                                   # noqa: E731
    cli = [sys.executable, "-m", "afismc.apps.cli"]
    out = {"help_s": med([wall(cli + ["--help"]) for _ in range(repeats)])}
    wall([sys.executable, "-c", _FIRST_TICK])                                # warm the cache
    out["first_tick_warm_s"] = med([wall([sys.executable, "-c", _FIRST_TICK]) for _ in range(repeats)])
    cold = []
    for _ in range(max(1, repeats - 1)):
        with tempfile.TemporaryDirectory(prefix="afismc-cold-") as cache:
            cold.append(wall([sys.executable, "-c", _FIRST_TICK], env=dict(os.environ, AFISMC_CACHE_DIR=cache)))
    out["first_tick_cold_s"] = med(cold)
    with tempfile.TemporaryDirectory(prefix="afismc-ramp-") as tmp:
        run = cli + ["run", str(experiments_dir() / "ramp.toml"), "--out", tmp]
        wall(run)
        out["ramp_run_warm_s"] = med([wall(run) for _ in range(repeats)])
    out["repeats"] = repeats
    return out


def rollout_throughput(runs: int = 16, threads: int | None = None) -> dict:
    """Physics-only throughput of the Monte Carlo's model on every core: ``mujoco.rollout`` of
    ``runs`` copies of its first run's own torques (10 s at 1 kHz), steps per wall second, with
    MuJoCo's global callbacks off as afismc's own stepping has them (the Python bindings' profiling
    timer ``mjcb_time`` made this denominator 2x slower: 8.7 against 4.3 us a step, measured, and
    the Monte Carlo above 100 % of it)."""
    from mujoco import rollout

    from afismc.robots.mjc import callbacks_off

    threads = threads or os.cpu_count() or 1
    exp = load_experiment(experiments_dir() / "montecarlo.toml")
    case = exp.study.cells[0] if exp.study is not None else exp.cases[0]
    res = run_case(case)
    plant = Plant(case.plant, case.control_period_s)
    plant.reset(res.signals[Q_RAD][0], res.signals[DQ_RAD_S][0])
    m = plant.model
    state0 = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, plant.data, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.zeros((res.signals[TAU_APPLIED_NM].shape[0] * plant.n_substeps, m.nu))
    ctrl[:, plant.actuator_ids] = np.repeat(res.signals[TAU_APPLIED_NM], plant.n_substeps, axis=0)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    init, control = np.repeat(state0[None], runs, axis=0), np.repeat(ctrl[None], runs, axis=0)
    with callbacks_off():
        rollout.rollout(m, datas, init[:threads], control[:threads])     # warm
        t0 = time.perf_counter()
        rollout.rollout(m, datas, init, control)
        wall_s = time.perf_counter() - t0
    return {"steps_per_s": runs * ctrl.shape[0] / wall_s, "runs": runs, "threads": threads, "wall_seconds": wall_s}


def run_bench(out_dir: Path = Path("bench"), mc_runs: int = 1000, quick: bool = False, log=print,
              against: str | None = None, study_sizes: tuple[int, ...] = (1000, 20000)) -> dict:
    """Measure everything; with ``against`` (a commit) also that commit's step and Monte Carlo
    figures beside this tree's (:func:`bench_against`), written under ``against``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log("fis: scikit-fuzzy vs ours ...")
    fis = bench_fis(n_inputs=20 if quick else 200, repeats=2 if quick else 5)
    log("step: closed loop vs mj_step ...")
    step, profile = bench_step(duration_s=0.5 if quick else 10.0, repeats=1 if quick else 5)
    robots = bench_robots(duration_s=0.5 if quick else 5.0, repeats=1 if quick else 5, log=log)
    log("peer: the tick a user would write without afismc ...")
    peer = bench_peer(step["closed_loop_us"], 0.02 if quick else 0.5)
    log("peers: what a user would really write ...")
    peers = bench_peers(ramp_ticks(0.5 if quick else 5.0, 1 if quick else 5), peer, 0.02 if quick else 0.5)
    log("start-up: --help, the first tick cold and warm, a warm afismc run ramp ...")
    startup = bench_startup(1 if quick else 3)
    log(f"montecarlo: {mc_runs if not quick else 8} runs ...")
    with tempfile.TemporaryDirectory() as tmp:
        mc = bench_montecarlo(8 if quick else mc_runs, Path(tmp))
    mc["rollout"] = rollout_throughput(4 if quick else 64)
    mc["rollout_fraction"] = mc["env_steps_per_s"] / mc["rollout"]["steps_per_s"]
    study, ray = bench_study((8, 16) if quick else study_sizes, 8 if quick else mc_runs, log)
    summary = bench_summary((100, 1000) if quick else (20_000, 100_000, 1_000_000), log)
    results = {"fis": fis, "step": step, "robots": robots, "peer": peer, "peers": peers, "startup": startup,
               "montecarlo": mc, "study": study, "summary": summary, "ray": ray,
               "machine": machine(),
               "quick": quick, "afismc": __version__}
    if against:
        results["against"] = bench_against(against, mc_runs, quick, log)
    results["goals"] = {
        "fis_speedup": {"goal": f">= {GOALS['fis_speedup_min']:g}", "met": fis["speedup"] >= GOALS["fis_speedup_min"]},
        "fis_max_abs_diff": {"goal": f"<= {GOALS['fis_max_abs_diff']:g}",
                             "met": fis["max_abs_diff"] <= GOALS["fis_max_abs_diff"]},
        "ratio_to_mj_step": {"goal": f"<= {GOALS['ratio_to_mj_step_max']:g}",
                             "met": step["ratio_to_mj_step"] <= GOALS["ratio_to_mj_step_max"]},
        "ratio_with_logging": {"goal": f"<= {GOALS['ratio_with_logging_max']:g}",
                               "met": step["ratio_with_logging"] <= GOALS["ratio_with_logging_max"]},
        "montecarlo_wall_seconds": {"goal": f"<= {GOALS['montecarlo_wall_seconds_max']:g} (1000 x 10 s)",
                                    "met": (mc["runs"] >= 1000 and mc["sim_seconds_each"] >= 10
                                            and mc["wall_seconds"] <= GOALS["montecarlo_wall_seconds_max"])},
        "montecarlo_peak_rss_mb": {"goal": f"<= {GOALS['montecarlo_peak_rss_mb_max']:g}",
                                   "met": mc["peak_rss_mb"] <= GOALS["montecarlo_peak_rss_mb_max"]},
        "study_peak_flat": {"goal": "largest study's peak <= 1.2 x the smallest's",
                            "met": study.get("peak_ratio_largest_to_smallest", 1.0) <= 1.2},
        "robots_ratio_to_mj_step": {"goal": f"every robot's closed-loop AFISMC tick <= {GOALS['robot_ratio_max']:g} x "
                                            "its mj_step",
                                    "met": all(v["ratio_to_mj_step"] <= GOALS["robot_ratio_max"]
                                               for v in robots.values())},
        "ray_within_10_percent": {"goal": "Ray wall without start-up <= 1.1 x local",
                                  "met": ray["ray_over_local"] <= 1.1},
    }
    write_text(out_dir / "results.json", json.dumps(results, indent=2))
    write_text(out_dir / "results.md", _markdown(results, profile))
    return results


def _markdown(r: dict, profile: str) -> str:
    f, s, m, mach = r["fis"], r["step"], r["montecarlo"], r["machine"]
    lines = ["# afismc benchmark" + (" (quick: sizes too small to be a measurement)" if r["quick"] else ""), "",
             f"{mach['date']}, {mach['cpu']}, {mach['cores']} cores, {mach['memory_gb'] or 0:.0f} GB; "
             f"afismc {r['afismc']} ({mach.get('git_commit')}), mujoco {mach.get('mujoco_version')}, numpy "
             f"{mach.get('numpy_version')}, numba {mach['numba']} ({mach['numba_threading_layer']})", "",
             "| figure | measured | goal | met |", "|---|---|---|---|"]
    g = r["goals"]
    rows = [("FIS-2 speedup vs scikit-fuzzy (per call)", f"{f['speedup']:.0f}x ({f['ours_us']:.2f} us vs "
             f"{f['skfuzzy_us']:.0f} us)", g["fis_speedup"]),
            ("FIS-2 max abs difference", f"{f['max_abs_diff']:.2g}", g["fis_max_abs_diff"]),
            ("closed-loop step / mj_step", f"{s['ratio_to_mj_step']:.2f} ({s['closed_loop_us']:.1f} us / "
             f"{s['mj_step_us']:.2f} us)", g["ratio_to_mj_step"]),
            ("with logging / mj_step", f"{s['ratio_with_logging']:.2f} ({s['with_logging_us']:.1f} us)",
             g["ratio_with_logging"]),
            ("Monte Carlo wall time", f"{m['wall_seconds']:.1f} s for {m['runs']} x {m['sim_seconds_each']:g} s "
             f"({m['env_steps_per_s']:.3g} steps/s)", g["montecarlo_wall_seconds"]),
            ("Monte Carlo peak memory", f"{m['peak_rss_mb']:.0f} MB", g["montecarlo_peak_rss_mb"]),
            ("study peak memory, largest / smallest",
             f"{r['study'].get('peak_ratio_largest_to_smallest', float('nan')):.2f}", g["study_peak_flat"]),
            ("Ray wall without start-up / local", f"{r['ray']['ray_over_local']:.2f}", g["ray_within_10_percent"]),
            ("worst robot tick / its mj_step", f"{max(v['ratio_to_mj_step'] for v in r['robots'].values()):.2f}",
             g["robots_ratio_to_mj_step"])]
    for name, val, goal in rows:
        lines.append(f"| {name} | {val} | {goal['goal']} | {'yes' if goal['met'] else '**no**'} |")
    lines += ["", "Per robot, AFISMC's study-mode tick (`Run.advance` over a 5 s sine, no assembly or recording) "
              "against MuJoCo's compiled `mj_step` loop (`mujoco.rollout`) replaying that run's own torques from "
              "its initial state (the same physics, bit for bit), CPU time of one thread, interleaved; median "
              "(and minimum) of the repeats:", "",
              "| robot | belief | joints | tick (us) | mj_step replay (us) | ratio | ratio of minima |",
              "|---|---|---|---|---|---|---|"]
    lines += [f"| {k} | {v['belief']} | {v['joints']} | {v['closed_loop_us']:.2f} | {v['mj_step_us']:.2f} | "
              f"{v['ratio_to_mj_step']:.2f} | {v.get('ratio_min_to_min', float('nan')):.2f} |"
              for k, v in r["robots"].items()]
    if r.get("peers"):
        lines += ["", "The peers a user would write (`afismc/apps/peer.py`), CPU µs per simulated ms on the ramp, "
                  "against afismc's study-mode tick of the same law (ratio = the peer's cost / afismc's):", "",
                  "| peer | law | µs per simulated ms | afismc (µs) | ratio |", "|---|---|---|---|---|"]
        for k, v in r["peers"].items():
            if v["us_per_sim_ms"] is None:
                lines.append(f"| {k} | {v['law']} | not run: {v['skipped']} | | |")
            else:
                lines.append(f"| {k} | {v['law']} | {v['us_per_sim_ms']:.1f} | {v['afismc_us_per_sim_ms']:.2f} | "
                             f"{v['ratio']:.1f}x |")
    if r.get("startup"):
        u = r["startup"]
        lines += ["", f"Start-up (wall, median of {u['repeats']} fresh processes): `afismc --help` "
                  f"{u['help_s']:.2f} s; "
                  f"import and the first tick {u['first_tick_warm_s']:.2f} s with the kernel cache warm, "
                  f"{u['first_tick_cold_s']:.1f} s with an empty one; a warm `afismc run experiments/ramp.toml` "
                  f"(3 cases of 10 s, every output) {u['ramp_run_warm_s']:.2f} s."]
    if "rollout_fraction" in m:
        ro = m["rollout"]
        lines += ["", f"Monte Carlo throughput: {m['env_steps_per_s']:.3g} steps/s, "
                  f"{m['rollout_fraction']:.0%} of `mujoco.rollout`'s physics-only {ro['steps_per_s']:.3g} steps/s "
                  f"on the same model ({ro['runs']} runs of its first run's torques, {ro['threads']} threads)."]
    lines += ["", "Other figures:", "",
              f"- FIS-2 through `evaluate_into` (the controllers' call): {f['ours_evaluate_into_us']:.2f} us "
              f"({f['speedup_evaluate_into']:.0f}x); in a batch of 3000: {f['ours_batch_us_per_evaluation']:.3f} us "
              "per evaluation.",
              "- mj_step in C without Python's per-call cost (`mj_step(m, d, nstep)`): "
              f"{s['mj_step_c_loop_us']:.2f} us; "
              f"the closed loop is {s['ratio_to_mj_step_c_loop']:.2f}x that.",
              f"- The peer (what a user would write without afismc: {r['peer']['peer']}): "
              f"{r['peer']['peer_tick_us']:.0f} us a tick against afismc's {r['peer']['afismc_tick_us']:.1f} us, "
              f"{r['peer']['ratio']:.0f}x, the same torques to {r['peer']['max_abs_torque_diff_nm']:.1g} N m over "
              f"{r['peer']['ticks']} ticks.",
              f"- Monte Carlo timings: {json.dumps(m['timings_s'])}",
              f"- Monte Carlo RMS error percentiles (rad): {json.dumps(m['rms_rad_percentiles'])}",
              *_study_lines(r),
              *_against_lines(r.get("against")),
              "", "## Where the closed loop's time goes (cProfile of a 2 s run, by own time)", "", "```",
              profile.strip(), "```", ""]
    return "\n".join(lines)


def _against_lines(a: dict | None) -> list[str]:
    if not a:
        return []
    return ["", f"Against commit {a['commit'][:10]} (alternately in fresh processes, this run, this machine; "
            "medians of 2 each):", "",
            "| figure | old | new | new / old |", "|---|---|---|---|",
            f"| closed-loop step / mj_step | {a['step_ratio_old']:.3f} | {a['step_ratio_new']:.3f} | "
            f"{a['step_new_over_old']:.3f} |",
            *([f"| closed-loop step (us) | {a['step_us_old']:.2f} | {a['step_us_new']:.2f} | "
               f"{a['step_us_new_over_old']:.3f} |"] if "step_us_old" in a else []),
            f"| Monte Carlo wall time (s) | {a['montecarlo_wall_s_old']:.1f} | {a['montecarlo_wall_s_new']:.1f} | "
            f"{a['montecarlo_new_over_old']:.3f} |",
            *([f"| warm `afismc run experiments/ramp.toml` (s, wall) | {a['ramp_run_s_old']:.2f} | "
               f"{a['ramp_run_s_new']:.2f} | {a['ramp_run_s_new'] / a['ramp_run_s_old']:.3f} |"]
              if "ramp_run_s_old" in a else []),
            f"| Monte Carlo peak memory (MB) | {a['montecarlo_peak_mb_old']:.0f} | {a['montecarlo_peak_mb_new']:.0f} | "
            f"{a['montecarlo_peak_mb_new'] / a['montecarlo_peak_mb_old']:.3f} |"]


def _study_lines(r: dict) -> list[str]:
    s, ray = r["study"], r["ray"]
    sizes = [v for k, v in s.items() if k.isdigit()]
    lines = ["", "Studies (`afismc montecarlo experiments/montecarlo.toml --runs N`, chunked, fresh processes):", "",
             "| runs | wall (s) | runs/s | peak memory (MB) | chunk | CPU s per simulated s |",
             "|---|---|---|---|---|---|"]
    for v in sizes:
        lines.append(f"| {v['runs']} | {v['wall_seconds']:.1f} | {v['runs_per_s']:.1f} | {v['peak_rss_mb']:.0f} | "
                     f"{v['chunk_runs']} | {v['cpu_seconds_per_run_second']:.4f} |")
    summ = [v for k, v in r.get("summary", {}).items() if k.isdigit()]
    if summ:
        lines += ["", "The study summary alone (`summarize` over the columns it reads, from one Parquet file of that "
                  "many runs, fresh processes; peak memory as Linux's VmHWM): what reading the columns and what the "
                  "summary itself add to the process's peak:", "",
                  "| runs | table (MB) | read adds (MB) | summary (s) | summary adds (MB) | summary bytes per run |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {v['runs']} | {v['table_mb']:.0f} | {v['read_added_mb']:.0f} | {v['summary_seconds']:.2f} | "
                  f"{v['added_mb']:.0f} | {v['added_bytes_per_run']:.0f} |" for v in summ]
    lines += ["", f"Ray ({ray['runs']} runs, a local instance on every core): {ray['ray_wall_seconds']:.1f} s, "
              f"of which {ray['ray_startup_seconds']:.1f} s start-up; without it {ray['ray_over_local']:.2f} x the "
              "local engine's "
              f"{ray['local_wall_seconds']:.1f} s; same results: {ray['same_percentiles']}."]
    return lines
