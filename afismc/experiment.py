"""Experiment file -> cases -> control loop -> result.

An experiment file (``experiments/<name>.toml``) is data only::

    description = "..."
    [defaults]                      # merged into every case (tables merge key by key)
    duration_s = 10.0
    [defaults.reference]
    kind = "ramp"
    [defaults.controller_params.ismc]   # per controller; afismc starts from the ismc table,
    gamma_nm = 20.0                     # so ISMC and AFISMC share their base gains
    [[cases]]
    name = "ISM"
    controller = "ismc"

Every key is checked against :class:`CaseConfig` and the controller's config; unknown keys,
wrong types and out-of-range values are errors that name the file and the key.  A case's
``reference`` replaces the default one when its ``kind`` differs.

The control loop (:func:`run_case`) is: measure (with noise), controller, actuators (input gain),
plant step with external disturbance, record.  Sample k holds the state at t_k = k dt and the
torque held over [t_k, t_k+1).  A diverging simulation raises after the samples so far are
recorded (they stay in the result and in every log).  For ISMC and AFISMC the same loop runs
compiled (:mod:`afismc.fastloop`, bit-identical); the sinks get their blocks on a background
thread, one block behind.
"""

from __future__ import annotations

import copy
import dataclasses
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from . import kinematics, metrics, references, uncertainty
from .beliefs import make_belief
from .config import ConfigError, build, to_dict
from .controllers import Context, controller_class, controller_config, make_controller
from .plant import DivergenceError, Plant, PlantOptions


@dataclass(frozen=True)
class CaseConfig:
    """One simulation: everything that makes it, resolved (this is what gets logged)."""
    name: str
    controller: str
    controller_params: Any = None          # the controller's frozen config
    #: planar3: corrected | as_printed; puma560: nominal | no_friction | rigid
    belief: Literal["corrected", "as_printed", "nominal", "no_friction", "rigid"] = "corrected"
    plant: PlantOptions = PlantOptions()
    reference: Any = references.RampRef()
    uncertainty: uncertainty.UncertaintyConfig = uncertainty.UncertaintyConfig()
    duration_s: float = dataclasses.field(default=10.0, metadata={"gt": 0.0, "le": 3600.0})
    control_period_s: float = dataclasses.field(default=0.001, metadata={"gt": 0.0, "le": 1.0})
    seed: int = dataclasses.field(default=0, metadata={"ge": 0})
    #: initial state: q_d(0) with dq_d(0), or q_d(0) at rest (a step always starts before its step)
    start: Literal["on_reference", "at_rest_on_reference"] = "on_reference"
    thesis: Any = None                     # {metric name: thesis value}, or None

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.control_period_s))


@dataclass(frozen=True)
class MonteCarloConfig:
    """A Monte Carlo study (an experiment file's ``[montecarlo]`` table; see :mod:`afismc.montecarlo`)."""
    runs: int = dataclasses.field(default=1000, metadata={"ge": 1, "le": 1_000_000})
    seed: int = dataclasses.field(default=0, metadata={"ge": 0})
    #: name of the template case; empty = the file's first case
    case: str = ""
    #: threads (shards) for physics and control; 0 = every core
    threads: int = dataclasses.field(default=0, metadata={"ge": 0})


@dataclass(frozen=True)
class Experiment:
    name: str
    path: Path
    description: str
    cases: tuple[CaseConfig, ...]
    source_text: str
    montecarlo: MonteCarloConfig | None = None
    tuning: Any = None          # afismc.tuning.TuningConfig from a [tuning] table, or None


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


_TOP_KEYS = {"description", "defaults", "cases", "montecarlo", "tuning"}


def load_experiment(path: str | Path) -> Experiment:
    """Read and fully validate an experiment file (nothing runs)."""
    path = Path(path)
    where = str(path)
    if not path.exists():
        known = sorted(p.stem for p in path.parent.glob("*.toml")) if path.parent.exists() else []
        raise ConfigError(f"{where}: no such experiment file; known in {path.parent}: {', '.join(known) or 'none'}")
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown key '{unknown[0]}'; allowed keys here: {', '.join(sorted(_TOP_KEYS))}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: key 'description' must be a string")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ConfigError(f"{where}: key 'defaults' must be a table")
    raw_cases = data.get("cases")
    if not isinstance(raw_cases, list) or not raw_cases:
        raise ConfigError(f"{where}: key 'cases' must be a non-empty array of tables ([[cases]])")
    cases = []
    names = set()
    for i, raw in enumerate(raw_cases):
        if not isinstance(raw, dict):
            raise ConfigError(f"{where}: cases[{i}] must be a table")
        case = case_from_dict(defaults, raw, where=f"{where}: cases[{i}]")
        if case.name in names:
            raise ConfigError(f"{where}: cases[{i}]: duplicate case name {case.name!r}")
        names.add(case.name)
        cases.append(case)
    mc = None
    if "montecarlo" in data:
        if not isinstance(data["montecarlo"], dict):
            raise ConfigError(f"{where}: key 'montecarlo' must be a table")
        mc = build(MonteCarloConfig, data["montecarlo"], where=where, prefix="montecarlo.")
        if mc.case and mc.case not in names:
            raise ConfigError(f"{where}: key 'montecarlo.case' = {mc.case!r} is not a case; allowed: "
                              + ", ".join(repr(c.name) for c in cases))
    tuning = None
    if "tuning" in data:
        from .tuning import tuning_from_dict
        if not isinstance(data["tuning"], dict):
            raise ConfigError(f"{where}: key 'tuning' must be a table")
        tuning = tuning_from_dict(data["tuning"], where)
        for name in tuning.cases:
            if name not in names:
                raise ConfigError(f"{where}: key 'tuning.cases' names {name!r}, not a case; allowed: "
                                  + ", ".join(repr(c.name) for c in cases))
    return Experiment(path.stem, path, description, tuple(cases), text, mc, tuning)


def case_from_dict(defaults: dict, raw: dict, where: str = "<case>") -> CaseConfig:
    """Merge a case table onto the defaults and validate it into a :class:`CaseConfig`."""
    d_ref = defaults.get("reference")
    merged = _merge({k: v for k, v in defaults.items() if k not in ("controller_params", "reference")},
                    {k: v for k, v in raw.items() if k not in ("controller_params", "reference")})
    controller = merged.get("controller")
    if not isinstance(controller, str):
        raise ConfigError(f"{where}: missing required key 'controller' (a string)")
    try:
        controller_class(controller)      # unknown name -> error listing the known ones
    except ConfigError as exc:
        raise ConfigError(f"{where}: key 'controller': {exc}") from None
    # controller params: defaults per controller (afismc inherits ismc's table), then the case's
    dparams = defaults.get("controller_params", {})
    if not isinstance(dparams, dict):
        raise ConfigError(f"{where}: defaults.controller_params must be a table of per-controller tables")
    for key in dparams:
        try:
            controller_class(key)
        except ConfigError as exc:
            raise ConfigError(f"{where}: defaults.controller_params.{key}: {exc}") from None
    chain = ["ismc", "afismc"] if controller == "afismc" else [controller]
    params: dict = {}
    for c in chain:
        params = _merge(params, dparams.get(c, {}))
    params = _merge(params, raw.get("controller_params", {}) or {})
    merged["controller_params"] = controller_config(controller, params, where)
    # reference: a case with another kind replaces the default reference entirely
    c_ref = raw.get("reference")
    if c_ref is not None and d_ref is not None and c_ref.get("kind", d_ref.get("kind")) != d_ref.get("kind"):
        ref_raw = c_ref
    else:
        ref_raw = _merge(d_ref or {}, c_ref or {})
    kind = ref_raw.get("kind", "ramp")
    if kind not in references.REFERENCE_KINDS:
        raise ConfigError(f"{where}: key 'reference.kind' = {kind!r} is not allowed; allowed: "
                          + ", ".join(repr(k) for k in references.REFERENCE_KINDS))
    merged["reference"] = build(references.REFERENCE_KINDS[kind], ref_raw, where=where, prefix="reference.")
    thesis = merged.get("thesis")
    if thesis is not None:
        if not isinstance(thesis, dict):
            raise ConfigError(f"{where}: key 'thesis' must be a table of metric = value")
        for k, v in thesis.items():
            if k not in metrics.ALL_METRICS:
                raise ConfigError(f"{where}: key 'thesis.{k}' is not a metric; allowed: "
                                  + ", ".join(sorted(metrics.ALL_METRICS)))
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: key 'thesis.{k}' must be a number")
        merged["thesis"] = {k: float(v) for k, v in thesis.items()}
    case = build(CaseConfig, merged, where=where)
    try:   # what needs the whole case: timing vs the model's timestep, the path vs the workspace
        build_case(case)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return case


# --- running --------------------------------------------------------------------------------

@dataclass
class RunResult:
    """One case's run: the config that made it, the time series and the metrics.

    Arrays have one row per control tick (``t_s``); joints along the last axis.
    """
    case: CaseConfig
    plant_info: dict
    t_s: np.ndarray
    signals: dict[str, np.ndarray]          # name -> (n_ticks, ...) arrays; see SIGNAL_UNITS
    metrics: dict = field(default_factory=dict)
    error: str | None = None                 # why the run failed (divergence), or None
    wall_s: float = 0.0
    files: dict = field(default_factory=lambda: {"mcap": None, "rrd": None, "plots": None, "data": None})

    @property
    def ok(self) -> bool:
        return self.error is None

    def e_rad(self) -> np.ndarray:
        return self.signals["q_rad"] - self.signals["q_des_rad"]


#: recorded signal -> unit (controller signals are added as "ctrl_<name>")
SIGNAL_UNITS = {
    "q_rad": "rad", "dq_rad_s": "rad/s", "q_des_rad": "rad", "dq_des_rad_s": "rad/s",
    "ddq_des_rad_s2": "rad/s^2", "tau_cmd_nm": "N m", "tau_applied_nm": "N m",
    "disturbance_nm": "N m", "tip_m": "m", "tip_des_m": "m",
    "body_pos_m": "m", "body_quat_wxyz": "1 (unit quaternion w, x, y, z)",
}
def controller_signal_units(controller: str) -> dict[str, str]:
    """Unit of each recorded controller signal ``ctrl_<name>`` of a controller."""
    return {f"ctrl_{k}": v for k, v in controller_class(controller).SIGNAL_UNITS.items()}


class Sink:
    """Something that receives a run as it happens (a log writer).  All methods optional."""

    def open(self, case: CaseConfig, plant: Plant, signal_names: list[str], context: dict) -> None: ...
    def write(self, k0: int, k1: int, t_s: np.ndarray, signals: dict[str, np.ndarray]) -> None: ...
    def close(self, result: RunResult) -> None: ...


class _SinkWriter:
    """Hands the sinks their blocks on one background thread, at most one block behind the loop.

    The compiled loop releases the GIL, so the sinks' Python work (MCAP encoding) runs on the other
    core meanwhile.  The recorded arrays are preallocated and a block's rows are final when it is
    handed over, so the thread reads them while the loop fills later rows.  A sink's exception
    is raised in the caller's thread at the next block or at :meth:`finish`.  Without sinks it
    does nothing.
    """

    def __init__(self, sinks):
        import queue
        import threading

        self.sinks = tuple(sinks)
        self.error: BaseException | None = None
        if not self.sinks:
            self.thread = None
            return
        self.queue = queue.Queue(maxsize=1)
        self.thread = threading.Thread(target=self._work, name="afismc-sinks", daemon=True)
        self.thread.start()

    def _work(self):
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is None:
                try:
                    for s in self.sinks:
                        s.write(*item)
                except BaseException as exc:      # re-raised in the caller's thread
                    self.error = exc

    def _raise(self):
        if self.error is not None:
            exc, self.error = self.error, None
            raise exc

    def write(self, k0: int, k1: int, t_s, signals) -> None:
        if self.thread is None:
            return
        self._raise()
        self.queue.put((k0, k1, t_s, signals))

    def finish(self) -> None:
        """Wait until every block is written (then the sinks may be closed)."""
        if self.thread is None:
            return
        self.queue.put(None)
        self.thread.join()
        self.thread = None
        self._raise()


def build_case(case: CaseConfig):
    """(plant, controller, time grid, reference arrays, rng) for a case, validated before running."""
    rng = np.random.default_rng(case.seed)
    plant_opts = uncertainty.perturbed_plant(case.plant, case.uncertainty, rng)
    plant = Plant(plant_opts, case.control_period_s)
    belief = make_belief(case.plant, case.belief)
    ctx = Context(belief, plant.n_joints, plant.control_period_s, plant.torque_limit_nm)
    controller = make_controller(case.controller, case.controller_params, ctx)
    t = np.arange(case.n_steps) * plant.control_period_s
    ref = references.sample(case.reference, t, plant.n_joints)
    return plant, controller, t, ref, rng


def run_case(case: CaseConfig, sinks: tuple[Sink, ...] = (), progress=None,
             flush_every: int = 500, compiled: bool = True) -> RunResult:
    """Run one case to the end (or to a divergence, recorded in ``result.error``).

    With ``compiled`` (the default) the loop runs compiled where the controller and belief allow
    (:mod:`afismc.fastloop`; the same results bit for bit), else in Python.

    ``progress(k, n)`` is called every ``flush_every`` ticks; sinks receive the recorded rows in
    blocks of ``flush_every`` ticks.
    """
    wall0 = time.perf_counter()
    plant, ctrl, t, (q_des, dq_des, ddq_des), rng = build_case(case)
    n, N = plant.n_joints, len(t)
    noise_q, noise_dq = uncertainty.measurement_noise(case.uncertainty, N, n, rng)
    dist = uncertainty.disturbance_nm(case.uncertainty, t, n, rng)
    gain = 1.0 + case.uncertainty.input_gain_error
    tip_des = _tip_of(case, q_des)
    rec = {k: np.full((N, n), np.nan) for k in ("q_rad", "dq_rad_s", "tau_cmd_nm", "tau_applied_nm")}
    rec["tip_m"] = np.full((N, 3), np.nan)
    nb = len(plant.body_names)
    rec["body_pos_m"] = np.full((N, nb, 3), np.nan)
    rec["body_quat_wxyz"] = np.full((N, nb, 4), np.nan)
    ctrl_block = np.full((len(ctrl.SIGNALS), N, n), np.nan)        # one copy per tick records them all
    csig = {f"ctrl_{k}": ctrl_block[i] for i, k in enumerate(ctrl.SIGNALS)}
    plant.reset(*initial_state(case, q_des, dq_des))
    ctrl.reset(1)
    fixed = {"q_des_rad": q_des, "dq_des_rad_s": dq_des, "ddq_des_rad_s2": ddq_des,
             "disturbance_nm": dist, "tip_des_m": tip_des}
    signals = {**fixed, **rec, **csig}
    context = {"plant": plant.describe(), "n_steps": N}
    for s in sinks:
        s.open(case, plant, list(signals), context)
    writer = _SinkWriter(sinks)        # writes the blocks on a thread while the loop runs on
    error = None
    raised = None
    k_done = 0
    flushed = 0
    # preallocated: the loop allocates nothing it can avoid and looks nothing up by name
    qm = np.empty((1, n))
    dqm = np.empty((1, n))
    q = np.empty(n)
    dq = np.empty(n)
    applied = np.empty(n)
    rec_q, rec_dq = rec["q_rad"], rec["dq_rad_s"]
    rec_cmd, rec_applied, rec_tip = rec["tau_cmd_nm"], rec["tau_applied_nm"], rec["tip_m"]
    rec_pos, rec_quat = rec["body_pos_m"], rec["body_quat_wxyz"]
    noisy_q = bool(case.uncertainty.noise_q_rad)
    noisy_dq = bool(case.uncertainty.noise_dq_rad_s)
    q_in = qm if noisy_q else q[None]            # without noise the controller reads q itself
    dq_in = dqm if noisy_dq else dq[None]
    q_des3, dq_des3, ddq_des3 = q_des[:, None], dq_des[:, None], ddq_des[:, None]   # (N, 1, n)
    fast = None
    if compiled:
        from . import fastloop
        fast = fastloop.plan(plant, ctrl, case, noise_q, noise_dq, dist, (q_des, dq_des, ddq_des),
                             (rec_q, rec_dq, rec_cmd, rec_applied, rec_tip, rec_pos, rec_quat), ctrl_block, gain)
    try:
        if fast is not None:                       # the compiled loop, a block per call
            while k_done < N:
                k_done, check = fast.run(k_done, min(N, flushed + flush_every))
                if check:
                    plant._check()             # raises DivergenceError, or clears a harmless warning
                if k_done - flushed >= flush_every:
                    writer.write(flushed, k_done, t, signals)
                    flushed = k_done
                    if progress is not None:
                        progress(k_done, N)
        else:                                      # the Python loop
            for k in range(N):
                plant.joint_state_into(q, dq)
                if noisy_q:
                    np.add(q, noise_q[k], out=qm[0])
                if noisy_dq:
                    np.add(dq, noise_dq[k], out=dqm[0])
                tau = ctrl(q_in, dq_in, q_des3[k], dq_des3[k], ddq_des3[k])[0]
                np.multiply(tau, gain, out=applied)
                rec_q[k] = q
                rec_dq[k] = dq
                rec_cmd[k] = tau
                rec_applied[k] = applied
                rec_tip[k] = plant.tip_position()
                plant.body_poses_into(rec_pos[k], rec_quat[k])
                ctrl_block[:, k] = ctrl.signal_block[:, 0]
                k_done = k + 1
                plant.step(applied, dist[k])
                if k_done - flushed >= flush_every:
                    writer.write(flushed, k_done, t, signals)
                    flushed = k_done
                    if progress is not None:
                        progress(k_done, N)
    except DivergenceError as exc:
        error = str(exc)
    except BaseException as exc:     # a bug or Ctrl-C: finish the logs (marked failed), then re-raise
        error = f"{type(exc).__name__}: {exc}"
        raised = exc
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
        progress(N, N)
    for s in sinks:
        s.close(result)
    if raised is not None:
        raise raised
    return result


def initial_state(case: CaseConfig, q_des: np.ndarray, dq_des: np.ndarray):
    """(q rad, dq rad/s) at t = 0: on the reference, or for a step, at its value before the step."""
    if isinstance(case.reference, references.StepRef):
        (q0,), _, _ = references.sample(case.reference, np.array([-1.0]), len(q_des[0]))
        return q0, np.zeros_like(q0)
    if case.start == "on_reference":
        return q_des[0], dq_des[0]
    return q_des[0], np.zeros_like(q_des[0])


def tip_function(case: CaseConfig):
    """The case's forward kinematics, resolved once: q (rad, (N, n)) -> tool point (world m, (N, 3))."""
    if case.plant.model == "planar3":
        def planar(q):
            pose = kinematics.forward(q)
            return np.stack([pose[:, 0], np.zeros(len(q)), pose[:, 1]], axis=-1)
        return planar
    if case.plant.model == "puma560":
        from .beliefs.puma560 import Puma560Belief
        return Puma560Belief("rigid", case.plant.weld, case.plant.weld_rad).tool_position
    raise ConfigError(f"no kinematics for model {case.plant.model!r}")


def _tip_of(case: CaseConfig, q: np.ndarray) -> np.ndarray:
    """Tool-point positions (world m, (N, 3)) for joint angles q, from the kinematics."""
    return tip_function(case)(q)


def compute_metrics(result: RunResult, torque_limit_nm) -> dict:
    sig = result.signals
    if len(result.t_s) == 0:
        return {}
    dt = result.case.control_period_s
    m = metrics.tracking_metrics(result.t_s, result.e_rad(), sig["tau_cmd_nm"], dt, torque_limit_nm)
    m.update(metrics.cartesian_metrics(sig["tip_m"], sig["tip_des_m"]))
    ref = result.case.reference
    if isinstance(ref, references.StepRef):
        q0 = sig["q_des_rad"][0] if ref.step_time_s > 0 else sig["q_rad"][0]
        m.update(metrics.step_metrics(result.t_s, sig["q_rad"], q0, sig["q_des_rad"][-1], ref.step_time_s))
    return m


def case_summary(result: RunResult) -> dict:
    """The summary.json entry of a case (public contract: fields may be added, none renamed)."""
    c = result.case
    return {
        "name": c.name,
        "controller": c.controller,
        "belief": c.belief,
        "uncertainty": c.uncertainty.label(),
        "uncertainty_config": to_dict(c.uncertainty),
        "metrics": result.metrics,
        "thesis": c.thesis,
        "files": dict(result.files),
        "ok": result.ok,
        "error": result.error,
        "wall_s": result.wall_s,
        "config": to_dict(c),
    }


def write_case_data(result: RunResult, path: Path) -> Path:
    """All recorded arrays of a case as a compressed .npz (t_s plus every signal)."""
    np.savez_compressed(path, t_s=result.t_s, **result.signals)
    return path


def default_sinks(exp: Experiment, case: CaseConfig, out_dir: Path) -> list:
    """The logs of a case: ``<case>.mcap`` (the record) and ``<case>.rrd`` (the look)."""
    from .logs.mcap_log import McapSink
    from .logs.rerun_log import RerunSink

    stem = safe_name(case.name)
    return [McapSink(out_dir / f"{stem}.mcap", exp.name, exp.path, exp.source_text),
            RerunSink(out_dir / f"{stem}.rrd", exp.name)]


def run_experiment(exp: Experiment, out_root: Path = Path("runs"), *, sinks_for=None,
                   on_case_start=None, progress=None, plots: bool = True,
                   logs: bool = True) -> tuple[list[RunResult], dict]:
    """Run every case of ``exp``; write ``<out_root>/<name>/summary.json``, data, plots and logs.

    ``sinks_for(case, out_dir)`` returns the sinks (log writers) of a case (default: an MCAP and a
    Rerun recording per case, see :func:`default_sinks`; none with ``logs=False``);
    ``on_case_start(i, case)`` and ``progress(k, n)`` report progress.  Returns (results, summary).
    """
    import json

    from . import plots as plotting

    out = Path(out_root) / exp.name
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, case in enumerate(exp.cases):
        if on_case_start is not None:
            on_case_start(i, case)
        if sinks_for is not None:
            sinks = tuple(sinks_for(case, out))
        else:
            sinks = tuple(default_sinks(exp, case, out)) if logs else ()
        res = run_case(case, sinks=sinks, progress=progress)
        stem = safe_name(case.name)
        res.files["data"] = str(write_case_data(res, out / f"{stem}.npz"))
        if plots:
            res.files["plots"] = [str(plotting.case_figure(res, out / f"{stem}.png"))]
        results.append(res)
    summary = {
        "experiment": exp.name,
        "description": exp.description,
        "cases": [case_summary(r) for r in results],
    }
    if plots and results:
        cmp = plotting.compare_figure(results, out / "compare.png", f"{exp.name}: tracking error")
        summary["files"] = {"compare_plot": str(cmp)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    return results, summary


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def safe_name(name: str) -> str:
    """A case name as a file stem: 'AFISM+20%' -> 'AFISM+20pct'."""
    out = name.replace("%", "pct")
    return "".join(ch if ch.isalnum() or ch in "+-_." else "_" for ch in out)
