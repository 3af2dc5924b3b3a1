"""One tuning procedure for every controller of a comparison (an experiment file's ``[tuning]``).

The procedure, the same for all: a fixed budget of runs on a *tuning* reference (different from
the evaluation one), minimising one metric (by default the joint RMS error), from the case's own
gains (trial 0).  Every tunable gain is searched independently:

* what a law declares tunable (its ``TUNABLE``, :class:`afismc.controllers.base.Controller`), and
  nothing else, never guessed from a name: a ``"gain"`` log-uniform within [start / spread,
  start x spread] (``spread`` = 10 by default), one value shared by all joints when the start
  has one value, one per joint when it has one per joint; an ``"order"`` uniform within
  [0.5, 1.5]; an explicit ``(low, high, "log" | "linear")`` within its range;
* and, only when ``search_also`` names them, numbers of the law's ``TUNABLE_ON_REQUEST``, drawn the
  same way: ISMC's and AFISMC's boundary layer ``phi_rad_s`` (a gain) and the phi rule's bound
  ``loop_gain_max`` (0.1 .. 1.9; :mod:`afismc.controllers.phi_rule`).

``sampler = "tpe"`` (the default) searches with Optuna's TPE sampler, seeded; trials are kept in
a journal file (``runs/<name>/tuning/<case>.journal``), so a stopped tuning resumes where it
stopped (every finished trial kept; the trials after the stop come from a sampler seeded anew, so
they may differ from an uninterrupted tuning's), and a larger budget continues it; ``workers`` > 1
runs trials in parallel threads, each with its own sampler seed (then the order of the trials,
and so the result, depends on timing); ``pruning`` stops a trial early, at a quarter, half or three
quarters of its run, when its error so far is worse than the median of the
trials before it.  ``sampler = "random"`` is the first release's random search (its draws exactly).
A run that diverges or saturates more than ``max_saturation`` of its samples scores infinity, and
so does one whose chattering exceeds ``max_chattering_nm_per_s`` when that is set (then also the
constraint of Optuna's constrained TPE: the sampler learns where the bound holds); every trial's
objective and chattering are kept and drawn, with their Pareto front, beside the history.  The
result is the best trial's controller parameters, to be written into the experiment file (with
the procedure, budget and seed stated there), and each case's optimisation history as a PNG.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from afismc import interrupts
from afismc.config import build, param, to_dict
from afismc.controllers import controller_class
from afismc.controllers.user import LawParams
from afismc.errors import ConfigError, OutputError
from afismc.files import atomic, safe_name, strict_json
from afismc.plots import save_png
from afismc.sim import metrics, references
from afismc.sim.case import CaseConfig, assemble
from afismc.sim.plant import DivergenceError
from afismc.sim.references import ReferenceConfig
from afismc.sim.simulate import Run


class Dim(NamedTuple):
    """One searched number: ``key`` (Optuna's name: the field, or ``field[i]`` for joint i), the
    field, the joint (None: shared by all) and its range (low, high, log) from the law's TUNABLE."""
    key: str
    field: str
    joint: int | None
    how: str | tuple[float, float, str]          # "gain", "order" or (low, high, "log" | "linear")


@dataclass(frozen=True)
class TuningConfig:
    """The ``[tuning]`` table: which cases, how many runs each, on which reference, how searched."""
    cases: tuple[str, ...] = param(("",), doc="names of the cases to tune (each gets the same budget)")
    budget: int = param(48, ge=1, le=10_000, doc="runs per case, the start included")
    seed: int = param(0, ge=0, doc="seed of the search")
    duration_s: float = param(3.0, gt=0.0, le=600.0, doc="length of each tuning run, s")
    spread: float = param(10.0, gt=1.0, le=1e6, doc="gains drawn within [start / spread, start x spread], 1")
    objective: str = param("rms_rad", doc="the metric minimised (a key of afismc.sim.metrics.ALL_METRICS)")
    max_saturation: float = param(0.05, ge=0.0, le=1.0,
                                  doc="runs saturating more than this fraction of samples score inf, 1")
    max_chattering_nm_per_s: float | None = param(
        None, gt=0.0, doc="a run whose chattering (total variation of tau per second, summed over joints) exceeds "
                          "this scores inf, N m/s; with sampler = tpe it is also the TPE's constraint; None: no bound")
    reference: ReferenceConfig | None = param(None, doc="the tuning reference (a reference table with its kind); "
                                              "required unless tuning_set is given")
    tuning_set: str = param("", empty_ok=True, doc="a sweep experiment file (relative to this one) whose distinct "
                            "cells are the tuning set: each trial runs the tuned controller with its gains on "
                            "every cell (the cell's arm, belief, reference, start, uncertainty and duration) and "
                            "scores the geometric mean of the objective (inf if any run diverges or saturates); "
                            "empty: the tuning reference")
    sampler: Literal["tpe", "random"] = param("tpe", doc="tpe: Optuna's TPE, seeded; random: the first "
                                              "release's random search")
    workers: int = param(1, ge=1, le=64, doc="trials in parallel (threads), each sampler with its own seed")
    start: Literal["case", "arm"] = param(
        "case", doc="trial 0: case, the case's own gains; arm, the switching gain gamma_nm of each joint from the "
                    "arm itself (afismc.studies.tuning.arm_start: half the believed torque along the tuning "
                    "reference, within 1-50 % of the joint's limit), for a law with gamma_nm")
    pruning: bool = param(False, doc="stop a trial at 1/4, 1/2 or 3/4 of its run when worse than the median")
    search_also: tuple[str, ...] = param(
        (), empty_ok=True, doc="parameters searched besides the law's TUNABLE, from its TUNABLE_ON_REQUEST (ISMC "
                               "and AFISMC: phi_rad_s, searched like a gain, and loop_gain_max, uniform in "
                               "0.1 .. 1.9); empty: the TUNABLE alone")


def tuning_from_dict(data: dict, where: str) -> TuningConfig:
    ref = data.get("reference")
    cfg = build(TuningConfig, {k: v for k, v in data.items() if k != "reference"}, where=where, prefix="tuning.")
    if cfg.tuning_set:
        if ref is not None:
            raise ConfigError(f"{where}: keys 'tuning.reference' and 'tuning.tuning_set' are both given; allowed: "
                              "one (a tuning reference, or a sweep whose cells are the tuning set)")
        if cfg.pruning:
            raise ConfigError(f"{where}: key 'tuning.pruning' = true is for one tuning reference; allowed with "
                              "tuning_set: false (a set's runs are scored whole)")
        return cfg
    if not isinstance(ref, dict):
        raise ConfigError(f"{where}: key 'tuning.reference' must be a reference table (the tuning reference), or "
                          "give 'tuning.tuning_set' (a sweep file whose cells are the tuning set)")
    ref_cfg = references.reference_from_dict(ref, where, prefix="tuning.reference.")
    if cfg.objective not in metrics.ONLINE or "per_joint" in cfg.objective:
        raise ConfigError(f"{where}: key 'tuning.objective' = {cfg.objective!r} is not a run metric; allowed: "
                          + ", ".join(k for k in metrics.ONLINE if "per_joint" not in k))
    return dataclasses.replace(cfg, reference=ref_cfg)


def tuning_table(data: dict, where: str, cases, path: Path, load) -> tuple[TuningConfig, tuple]:
    """A file's ``[tuning]`` table, its cases checked against the file's (``cases``, CaseConfigs)
    and its ``search_also`` against their laws, and the cells of its tuning set (loaded with
    ``load``, the experiment loader; () without one)."""
    cfg = tuning_from_dict(data, where)
    by_name = {c.name: c for c in cases}
    for name in cfg.cases:
        if name not in by_name:
            raise ConfigError(f"{where}: key 'tuning.cases' names {name!r}, not a case; allowed: "
                              + ", ".join(repr(n) for n in by_name))
        try:
            search_space(by_name[name].controller, by_name[name].controller_params, cfg.search_also)
        except ConfigError as exc:
            raise ConfigError(f"{where}: case {name!r}: {exc}") from None
    return cfg, (tuning_set_cells(path, cfg.tuning_set, where, load) if cfg.tuning_set else ())


_LOADING_SETS: set[Path] = set()


def tuning_set_cells(path: Path, name: str, where: str, load) -> tuple[CaseConfig, ...]:
    """The cells of the sweep ``tuning.tuning_set`` names (relative to the file ``path``), loaded
    with ``load`` (the experiment loader); refused naming the key when it is missing, not a sweep,
    or leads back to a file being loaded."""
    target = (Path(path).parent / name).resolve()
    if not target.is_file():
        raise ConfigError(f"{where}: key 'tuning.tuning_set' = {name!r}: no such file {Path(path).parent / name}; "
                          "allowed: a sweep experiment file, relative to this one")
    if target in _LOADING_SETS or target == Path(path).resolve():
        raise ConfigError(f"{where}: key 'tuning.tuning_set' = {name!r} leads back to a file being loaded; "
                          "allowed: a sweep that is not itself tuned on this file")
    _LOADING_SETS.add(target)
    try:
        tset = load(target)
    finally:
        _LOADING_SETS.discard(target)
    if tset.study is None or tset.study.kind != "sweep":
        raise ConfigError(f"{where}: key 'tuning.tuning_set' = {name!r} is not a sweep; allowed: an experiment "
                          "file with a [sweep]")
    return tuple(tset.study.cells)


def _get(params, name: str):
    return dict(params.values)[name] if isinstance(params, LawParams) else getattr(params, name)


def _replace(params, changes: dict):
    if isinstance(params, LawParams):
        return dataclasses.replace(params, values=tuple((k, changes.get(k, v)) for k, v in params.values))
    return dataclasses.replace(params, **changes)


def search_space(controller: str, params, also: tuple[str, ...] = ()) -> list[Dim]:
    """The numbers a tuning of ``controller`` from ``params`` searches (see the module docstring):
    its TUNABLE, and the names ``also`` (``[tuning] search_also``) of its TUNABLE_ON_REQUEST."""
    cls = controller_class(controller)
    on_request = getattr(cls, "TUNABLE_ON_REQUEST", {})
    unknown = [a for a in also if a not in on_request]
    if unknown:
        raise ConfigError(f"tuning.search_also = {list(also)}: controller {controller} cannot search {unknown} on "
                          f"request; allowed: {sorted(on_request) or 'nothing (it declares no TUNABLE_ON_REQUEST)'}")
    declared = dict(cls.TUNABLE) | {a: on_request[a] for a in also}
    names = ([k for k, _ in params.values] if isinstance(params, LawParams)
             else [f.name for f in dataclasses.fields(params)])
    dims = []
    for name in names:
        if name not in declared:
            continue
        start = _get(params, name)
        if isinstance(start, tuple) and len(start) > 1:
            dims += [Dim(f"{name}[{i}]", name, i, declared[name]) for i in range(len(start))]
        else:
            dims.append(Dim(name, name, None, declared[name]))
    return dims


def _start(params, d: Dim) -> float:
    v = _get(params, d.field)
    return float(v[d.joint if d.joint is not None else 0]) if isinstance(v, tuple) else float(v)


def with_values(params, dims: list[Dim], values: dict):
    """``params`` with the searched numbers ``values`` (Dim key -> value) put in their fields."""
    changes: dict = {}
    for d in dims:
        if d.key not in values:
            continue
        v = float(values[d.key])
        start = _get(params, d.field)
        if not isinstance(start, tuple):
            changes[d.field] = v
        elif d.joint is None:
            changes[d.field] = (v,)
        else:
            row = list(changes.get(d.field, start))
            row[d.joint] = v
            changes[d.field] = tuple(row)
    return _replace(params, changes)


def _range(d: Dim, start: float, spread: float) -> tuple[float, float, bool] | None:
    """(low, high, log) of a searched number, or None for a gain whose start is not positive."""
    if d.how == "order":
        return 0.5, 1.5, False
    if isinstance(d.how, str):                 # "gain"
        return (start / spread, start * spread, True) if start > 0.0 else None
    lo, hi, scale = d.how
    return float(lo), float(hi), scale == "log"


def candidates(controller: str, params, budget: int, spread: float, rng: np.random.Generator,
               also: tuple[str, ...] = ()) -> list:
    """The budget's controller configs: the start, then random draws (see the module docstring)."""
    dims = search_space(controller, params, also)
    out = [params]
    for _ in range(budget - 1):
        values = {}
        for d in dims:
            start = _start(params, d)
            r = _range(d, start, spread)
            if r is None:
                continue
            if d.how == "gain":                 # the first release's draw: start x exp(U(-ln s, ln s))
                values[d.key] = float(start * math.exp(rng.uniform(-math.log(spread), math.log(spread))))
            elif r[2]:
                values[d.key] = float(math.exp(rng.uniform(math.log(r[0]), math.log(r[1]))))
            else:
                values[d.key] = float(rng.uniform(r[0], r[1]))
        out.append(with_values(params, dims, values))
    return out


def score(case: CaseConfig, objective: str, max_saturation: float, report=None,
          max_chattering: float | None = None) -> tuple[float, dict]:
    """The objective of one run (inf if it diverges or saturates too much), and its metrics.

    ``report(fraction, value_so_far)`` is called at 1/4, 1/2 and 3/4 of the run and may return True
    to stop it there (pruning); the run then scores the value so far, marked ``pruned``.
    """
    run = Run(assemble(case), record=False)
    N, dt = run.n_steps, run.a.plant.control_period_s
    try:
        for part in (1, 2, 3, 4):
            run.advance(N * part // 4)
            if part < 4 and report is not None:
                so_far = metrics.finish_sums(run.sums, dt)
                if report(part / 4, _value(so_far, objective, max_saturation, max_chattering)):
                    return _value(so_far, objective, max_saturation, max_chattering), so_far | {"pruned": True}
    except DivergenceError:
        return math.inf, {}
    m = metrics.finish_sums(run.sums, dt)
    return _value(m, objective, max_saturation, max_chattering), m


def set_cases(case: CaseConfig, cells, params) -> list[CaseConfig]:
    """The tuning set's runs for ``case``'s controller with ``params``: every distinct cell of the
    set (its arm, belief, reference, start, uncertainty, duration), in the set's order."""
    from afismc.studies.claims import same_run_key

    out, seen = [], set()
    for i, cell in enumerate(cells):
        c = dataclasses.replace(cell, name=f"{case.name} @ {i}", controller=case.controller, controller_params=params,
                                thesis=None)
        key = same_run_key(c)                        # a step's two starts are one run
        if key not in seen:
            seen.add(key)
            out.append(c)
    return out


def score_set(cases: list[CaseConfig], objective: str, max_saturation: float,
              max_chattering: float | None = None) -> tuple[float, dict]:
    """The geometric mean of the objective over ``cases`` (run as one batch), inf when any run
    diverges, saturates more than ``max_saturation`` or chatters more than ``max_chattering``
    (N m/s); and the per-run values, with the largest chattering and saturation of the set."""
    from afismc.sim.simulate import run_batch

    batch = run_batch(cases)
    values: list[float] = []
    worst = {"chattering_nm_per_s": 0.0, "saturation_fraction": 0.0}
    for i in range(len(cases)):
        if not batch.ok[i]:
            return math.inf, {"values": values}
        m = {k: float(batch.metrics[k][i]) for k in (objective, "saturation_fraction", "chattering_nm_per_s")}
        worst = {k: max(v, m[k]) for k, v in worst.items()}
        values.append(_value(m, objective, max_saturation, max_chattering))
    if not all(math.isfinite(v) and v > 0 for v in values):
        return math.inf, {"values": values} | worst
    return float(np.exp(np.mean(np.log(values)))), {"values": values} | worst


def _value(m: dict, objective: str, max_saturation: float, max_chattering: float | None = None) -> float:
    if m.get("saturation_fraction", 0.0) > max_saturation:
        return math.inf
    if max_chattering is not None and not m.get("chattering_nm_per_s", math.inf) <= max_chattering:
        return math.inf
    v = float(m[objective])
    return v if math.isfinite(v) else math.inf


def _tuned(controller: str, params, also: tuple[str, ...] = ()) -> dict:
    fields = {d.field for d in search_space(controller, params, also)}
    values = dict(params.values) if isinstance(params, LawParams) else to_dict(params)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items() if k in fields}


def tune_case(case: CaseConfig, cfg: TuningConfig, progress=None, journal_dir: Path | None = None,
              tuning_set: tuple[CaseConfig, ...] = ()) -> dict:
    """Tune one case (see the module docstring); returns the best parameters and the trace.
    With ``cfg.tuning_set``, ``tuning_set`` is that sweep's cells."""
    if cfg.tuning_set and not tuning_set:
        raise ConfigError(f"tuning {case.name}: tuning_set {cfg.tuning_set!r} has no cells")
    if cfg.reference is None and not cfg.tuning_set:       # refused at load (tuning_from_dict)
        raise ConfigError(f"tuning {case.name}: no tuning reference")
    trial_case = dataclasses.replace(case, reference=cfg.reference or case.reference, duration_s=cfg.duration_s,
                                     thesis=None)
    if cfg.start == "arm":                        # trial 0 from the arm itself (arm_start)
        case = dataclasses.replace(case, controller_params=arm_start(trial_case))
        trial_case = dataclasses.replace(trial_case, controller_params=case.controller_params)

    def evaluate(params, report=None) -> tuple[float, dict]:
        """One trial's score: on the tuning set, or on the tuning reference (``report``: pruning)."""
        if tuning_set:
            return score_set(set_cases(case, tuning_set, params), cfg.objective, cfg.max_saturation,
                             cfg.max_chattering_nm_per_s)
        return score(dataclasses.replace(trial_case, controller_params=params), cfg.objective, cfg.max_saturation,
                     report, cfg.max_chattering_nm_per_s)

    for d in search_space(case.controller, case.controller_params, cfg.search_also):
        start = _start(case.controller_params, d)
        if d.how == "gain" and not start > 0.0:
            raise ConfigError(f"tuning {case.name}: controller_params.{d.key} starts at {start:g}; a TUNABLE "
                              "'gain' is searched within start / spread .. start x spread: allowed: a positive "
                              "start (or leave it out of TUNABLE)")
    if not search_space(case.controller, case.controller_params):
        raise ConfigError(f"tuning {case.name}: controller {case.controller} declares nothing tunable (its TUNABLE "
                          "names no parameter of its controller_params); nothing to search")
    if cfg.sampler == "random":
        return _random_search(case, evaluate, cfg, progress)
    return _optuna_search(case, evaluate, cfg, progress, journal_dir, _set_digest(tuning_set))


#: arm_start: the share of the believed torque the switching gain is to cover (Table 4.1's
#: uncertainty: links 20 % heavier and motors 20 % weaker need 1.2 / 0.8 = 1.5 times the believed
#: torque, an error of 0.5 of it), and the range of the joint's torque limit it is kept in
ARM_START_ERROR = 0.5
ARM_START_RANGE = (0.01, 0.5)


def arm_start(case: CaseConfig):
    """A starting switching gain for an arm nobody tuned: per joint, the torque error Table 4.1's
    uncertainty makes along the case's reference, Gamma_i = 0.5 max_t |tau0_i(t)| with tau0 =
    M0(q_d) q_dd_d + N0(q_d, q_d_d) (N m, the belief's computed torque of the reference), kept
    within 1-50 % of the joint's torque limit.  The sliding surface's gains (K_p, K_i: the error
    dynamics' bandwidth) stay the case's: they do not depend on the arm's inertia, Gamma does
    (eqs. 3.55-3.60: the switching term has to dominate the model error).  Returns the case's
    controller config with ``gamma_nm`` so set; a law without ``gamma_nm`` is refused."""
    params = case.controller_params
    if not dataclasses.is_dataclass(params) or "gamma_nm" not in {f.name for f in dataclasses.fields(params)}:
        raise ConfigError(f"tuning {case.name}: tuning.start = 'arm' sets the switching gain gamma_nm from the arm; "
                          f"controller {case.controller} has none; allowed: start = 'case'")
    a = assemble(case)
    belief = a.controller.ctx.belief
    q, dq, ddq = a.q_des_rad, a.dq_des_rad_s, a.ddq_des_rad_s2
    tau0 = np.einsum("tij,tj->ti", belief.mass_matrix(q), ddq) + belief.bias(q, dq)
    limit = np.asarray(a.plant.torque_limit_nm, dtype=float)
    lo, hi = ARM_START_RANGE
    gamma = np.clip(ARM_START_ERROR * np.abs(tau0).max(axis=0), lo * limit, hi * limit)
    return dataclasses.replace(params, gamma_nm=tuple(float(g) for g in gamma))


def _set_digest(cells) -> str:
    """What a tuning set holds (its cells), for the journal's fingerprint ("" without one)."""
    if not cells:
        return ""
    return hashlib.sha256(json.dumps([to_dict(c) for c in cells], sort_keys=True).encode()).hexdigest()


def _raw(m: dict, objective: str, value: float) -> dict:
    """What a trial measured, whatever it scored: the objective (a tuning set's is its score
    ``value``, the geometric mean, which is not kept per run), its chattering (N m/s) and
    saturation, None where not run."""
    def num(x):
        return float(x) if x is not None and math.isfinite(float(x)) else None

    return {"objective": num(value if "values" in m else m.get(objective)),
            "chattering_nm_per_s": num(m.get("chattering_nm_per_s")),
            "saturation_fraction": num(m.get("saturation_fraction"))}


def _result(case, cfg, trace, best_value, best_params, extra=None) -> dict:
    if best_params is None:
        bound = ("" if cfg.max_chattering_nm_per_s is None
                 else f", or chattered more than max_chattering_nm_per_s = {cfg.max_chattering_nm_per_s:g} N m/s")
        raise ConfigError(f"tuning {case.name}: every one of the {cfg.budget} candidates diverged or saturated "
                          f"(more than max_saturation = {cfg.max_saturation:g}){bound}")
    return {"case": case.name, "controller": case.controller, "objective": cfg.objective, "sampler": cfg.sampler,
            "start_value": trace[0], "best_value": best_value, "best_index": trace.index(best_value),
            "tuned": _tuned(case.controller, best_params, cfg.search_also), "trace": trace} | (extra or {})


def _random_search(case, evaluate, cfg, progress) -> dict:
    rng = np.random.default_rng([cfg.seed, sum(map(ord, case.name))])        # the first release's draws
    best, trace, chatter = (math.inf, None), [], []
    for i, params in enumerate(candidates(case.controller, case.controller_params, cfg.budget, cfg.spread, rng,
                                          cfg.search_also)):
        interrupts.check()
        value, m = evaluate(params)
        trace.append(value)
        chatter.append(_raw(m, cfg.objective, value))
        if value < best[0]:
            best = (value, params)
        if progress is not None:
            progress(case.name, i + 1, cfg.budget, best[0])
    return _result(case, cfg, trace, best[0], best[1], {"trials": chatter})


def _suggest(trial, controller: str, params, also: tuple[str, ...] = ()) -> Any:
    """The trial's controller config: every tunable number drawn from its range (module docstring)."""
    dims = search_space(controller, params, also)
    values = {}
    for d in dims:
        r = _range(d, _start(params, d), trial.study.user_attrs["spread"])
        if r is not None:
            values[d.key] = trial.suggest_float(d.key, r[0], r[1], log=r[2])
    return with_values(params, dims, values)


def _fingerprint(case: CaseConfig, cfg: TuningConfig, set_digest: str = "") -> str:
    data = {"case": to_dict(case), "tuning": to_dict(dataclasses.replace(cfg, cases=(), workers=1, budget=1))}
    if cfg.max_chattering_nm_per_s is None:          # (absent without a bound: older journals keep their print)
        del data["tuning"]["max_chattering_nm_per_s"]
    if cfg.start == "case":
        del data["tuning"]["start"]
    if not cfg.search_also:                          # (absent when empty: older journals keep their print)
        del data["tuning"]["search_also"]
    if set_digest:                                   # (absent without a set: older journals keep their print)
        data["tuning_set"] = set_digest
    from afismc.studies.sweep import file_digests

    files = file_digests([case])                      # the user's arm and law, by contents
    if files:
        data["files"] = files
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


class _Stopped(Exception):
    """An interrupt inside a trial, carried out of Optuna's optimize (which marks the trial FAIL
    for an Exception, but leaves it RUNNING for good for a BaseException such as Interrupted)."""


def repair_journal(path: Path) -> str | None:
    """Make ``path`` (an Optuna journal) readable, or refuse it: a torn last line (a kill or a full
    disk mid-write) is cut off, and the note returned; a line that is not JSON before the last one,
    or bytes that are not UTF-8, is a ConfigError naming the file and the line."""
    if not path.exists():
        return None
    data = path.read_bytes()
    lines = data.split(b"\n")
    complete, tail = lines[:-1], lines[-1]
    for i, line in enumerate(complete, start=1):
        try:
            json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise ConfigError(f"{path}: the tuning journal is damaged at line {i} (not a JSON record); delete it to "
                              "start this case's tuning over, or tune into another --out") from None
    if not tail:
        return None
    with atomic(path) as tmp:
        tmp.write_bytes(b"\n".join(complete) + (b"\n" if complete else b""))
    return f"{path}: its last record was cut off (a kill or a full disk); removed, {len(complete)} records kept"


def _open_study(case, cfg, journal_dir, seed: int, pruner, set_digest: str = ""):
    """The case's Optuna study, from its journal (repaired, or refused naming it), with the trials a
    kill left RUNNING failed and the start queued unless a finished trial holds it; its sampler is
    the constrained TPE when ``cfg`` bounds chattering (:func:`_tpe`)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.trial import TrialState

    if journal_dir is None:
        storage = optuna.storages.InMemoryStorage()
    else:
        journal_dir.mkdir(parents=True, exist_ok=True)
        journal = journal_dir / f"{safe_name(case.name)}.journal"
        note = repair_journal(journal)
        if note:
            print(f"note: {note}", file=sys.stderr)
        storage = JournalStorage(JournalFileBackend(str(journal)))  # type: ignore[assignment]  # (a BaseStorage)
    fp = _fingerprint(case, cfg, set_digest)
    try:
        study = optuna.create_study(study_name=case.name, storage=storage, direction="minimize", load_if_exists=True,
                                    sampler=_tpe(seed, cfg.max_chattering_nm_per_s is not None),
                                    pruner=pruner)
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"tuning {case.name}: {journal_dir} holds a journal Optuna cannot read ({exc}); delete it "
                          "to start over, or tune into another --out") from None
    if study.user_attrs.get("fingerprint", fp) != fp:
        raise ConfigError(f"tuning {case.name}: {journal_dir} holds a tuning of another config (case, reference, "
                          "budget or search); delete its journal or tune into another --out")
    for t in study.get_trials(deepcopy=False):       # a trial a kill left RUNNING never finishes: fail it
        if t.state == TrialState.RUNNING:
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
    if not study.trials:
        study.set_user_attr("fingerprint", fp)
        study.set_user_attr("spread", cfg.spread)
    dims = search_space(case.controller, case.controller_params, cfg.search_also)
    if not any(t.user_attrs.get("start") and t.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.WAITING)
               for t in study.get_trials(deepcopy=False)):
        study.enqueue_trial({d.key: _start(case.controller_params, d) for d in dims}, user_attrs={"start": True})
    return study, storage


def _optuna_search(case, evaluate, cfg, progress, journal_dir, set_digest: str = "") -> dict:
    import optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.ERROR)     # a trial cut by an interrupt is no warning
    seed = _case_seed(cfg.seed, case.name)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=5) if cfg.pruning else optuna.pruners.NopPruner()
    study, storage = _open_study(case, cfg, journal_dir, seed, pruner, set_digest)
    constrained = cfg.max_chattering_nm_per_s is not None
    dims = search_space(case.controller, case.controller_params, cfg.search_also)
    done = threading.Lock()

    def objective(trial) -> float:
        try:
            interrupts.check()
            params = _suggest(trial, case.controller, case.controller_params, cfg.search_also)

            def report(fraction, value):
                trial.report(value if math.isfinite(value) else 1e300, int(fraction * 4))
                return trial.should_prune()

            value, m = evaluate(params, report if cfg.pruning else None)
        except interrupts.Interrupted as exc:
            raise _Stopped() from exc
        raw = _raw(m, cfg.objective, value)
        for k, v in raw.items():
            trial.set_user_attr(k, v)
        if cfg.max_chattering_nm_per_s is not None:     # the constrained TPE's: <= 0 where the bound holds
            c = raw["chattering_nm_per_s"]
            trial.set_user_attr("constraint", [math.inf if c is None else c - cfg.max_chattering_nm_per_s])
        if m.get("pruned"):
            raise optuna.TrialPruned()
        if progress is not None:
            with done:
                progress(case.name, len(_finished(trial.study)), cfg.budget, _best(trial.study))
        return value

    stop = optuna.study.MaxTrialsCallback(cfg.budget, states=(TrialState.COMPLETE, TrialState.PRUNED))
    failures: list[BaseException] = []

    def work(s) -> None:
        try:
            s.optimize(objective, n_trials=cfg.budget, callbacks=[stop])
        except _Stopped as exc:
            failures.append(exc.__cause__ or exc)
        except BaseException as exc:           # raised again in the caller's thread below
            disk = _os_error(exc)               # the journal's disk is full, say (Optuna may wrap it)
            failures.append(exc if disk is None else OutputError(
                f"tuning {case.name}: cannot write its journal in {journal_dir}: {disk.strerror or disk}"))

    workers = []
    for w in range(cfg.workers):
        s = study if w == 0 else optuna.load_study(study_name=case.name, storage=storage, pruner=pruner,
                                                   sampler=_tpe(seed + w, constrained))
        workers.append(threading.Thread(target=work, args=(s,), daemon=True))
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    if failures:
        raise failures[0]
    finished = _finished(study)
    start = [t for t in finished if t.user_attrs.get("start")][:1]
    trials = (start + [t for t in finished if t not in start])[:cfg.budget]
    trace = [t.value if t.state == TrialState.COMPLETE else math.inf for t in trials]
    complete = [t for t in trials if t.state == TrialState.COMPLETE and math.isfinite(t.value)]
    if not complete:
        return _result(case, cfg, trace, math.inf, None)
    best = min(complete, key=lambda t: (t.value, t.number))
    params = case.controller_params if best.user_attrs.get("start") else with_values(
        case.controller_params, dims, best.params)
    extra = {"pruned": sum(t.state == TrialState.PRUNED for t in trials), "study": study,
             "trials": [{k: t.user_attrs.get(k) for k in ("objective", "chattering_nm_per_s", "saturation_fraction")}
                        for t in trials]}
    return _result(case, cfg, trace, best.value, params, extra)


def _os_error(exc: BaseException | None) -> OSError | None:
    """The OSError behind ``exc`` (itself, or in its chain of causes and contexts), if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _finished(study) -> list:
    """The study's trials that ran to the end or were pruned, in the order they were numbered."""
    from optuna.trial import TrialState

    return sorted((t for t in study.get_trials(deepcopy=False) if t.state in (TrialState.COMPLETE, TrialState.PRUNED)),
                  key=lambda t: t.number)


def _case_seed(seed: int, name: str) -> int:
    """A case's own sampler seed: independent streams per case from one study seed (as the random
    search draws with default_rng([seed, sum(map(ord, name))]))."""
    return int(np.random.SeedSequence([seed, sum(map(ord, name))]).generate_state(1)[0])


def _tpe(seed: int, constrained: bool = False):
    """Optuna's TPE, multivariate (the gains of a law act together, so their joint density is
    modelled); ``constrained``: with the chattering bound as its constraint (the trial's
    ``constraint`` attribute, <= 0 where the bound holds)."""
    import optuna

    if constrained:
        return optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                          constraints_func=lambda t: t.user_attrs.get("constraint", [math.inf]))
    return optuna.samplers.TPESampler(seed=seed, multivariate=True)


def _best(study) -> float:
    try:
        return float(study.best_value)
    except ValueError:
        return math.inf


def _history_png(result: dict, path: Path) -> Path:
    from afismc.plots import subplots

    v = np.array(result["trace"], dtype=float)
    fig, ax = subplots(figsize=(6, 3.5))
    ok = np.isfinite(v)
    ax.semilogy(np.flatnonzero(ok), v[ok], ".", color="#4c72b0", label="trial")
    best = np.minimum.accumulate(np.where(ok, v, np.inf))
    ax.semilogy(np.arange(len(v))[np.isfinite(best)], best[np.isfinite(best)], "-", color="k", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(result["objective"])
    ax.set_title(f"{result['case']} ({result['sampler']}): optimisation history", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path, 100)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """The indices of the points (objective, chattering) no other point beats in both (ties kept
    once), in rising chattering."""
    order = sorted(range(len(points)), key=lambda i: (points[i][1], points[i][0]))
    front, best = [], math.inf
    for i in order:
        if points[i][0] < best:
            front.append(i)
            best = points[i][0]
    return front


def _pareto_png(result: dict, cfg: TuningConfig, path: Path) -> Path:
    """Every trial's objective against its chattering (N m/s), the Pareto front of the trials
    within ``max_saturation``, the chattering bound (if any) and the chosen trial."""
    from afismc.plots import subplots

    trials = result.get("trials") or []
    pts = [(t["objective"], t["chattering_nm_per_s"], (t["saturation_fraction"] or 0.0) <= cfg.max_saturation)
           for t in trials if t.get("objective") is not None and t.get("chattering_nm_per_s") is not None]
    fig, ax = subplots(figsize=(6, 3.8))
    ok = [(o, c) for o, c, fine in pts if fine]
    bad = [(o, c) for o, c, fine in pts if not fine]
    if ok:
        ax.plot([c for _, c in ok], [o for o, _ in ok], ".", color="#4c72b0", label="trial")
        front = [ok[i] for i in pareto_front(ok)]
        ax.step([c for _, c in front], [o for o, _ in front], "-", where="post", color="k", lw=1,
                label="Pareto front")
    if bad:
        ax.plot([c for _, c in bad], [o for o, _ in bad], "x", color="#c44e52", label="saturated")
    if cfg.max_chattering_nm_per_s is not None:
        ax.axvline(cfg.max_chattering_nm_per_s, color="#dd8452", ls="--", label="chattering bound")
    best = result.get("best_index")
    if best is not None and best < len(trials) and trials[best].get("chattering_nm_per_s") is not None:
        ax.plot(trials[best]["chattering_nm_per_s"], trials[best]["objective"], "*", ms=12, color="#55a868",
                label="chosen")
    if pts and all(o > 0 for o, _, _ in pts):
        ax.set_yscale("log")
    if pts and all(c > 0 for _, c, _ in pts):
        ax.set_xscale("log")
    ax.set_xlabel("chattering (N m/s)")
    ax.set_ylabel(result["objective"])
    ax.set_title(f"{result['case']}: every trial, objective against chattering", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_png(fig, path, 100)


def tune_experiment(exp, cfg: TuningConfig, out_root: Path = Path("runs"), progress=None) -> dict:
    """Tune the cases of experiment ``exp`` (an :class:`afismc.experiment.Experiment`) that ``cfg`` names."""
    names = [c.name for c in exp.cases]
    chosen = [c for c in exp.cases if c.name in cfg.cases]
    missing = [n for n in cfg.cases if n not in names]
    if missing:
        raise ConfigError(f"{exp.path}: tuning.cases names {missing[0]!r}, not a case; allowed: "
                          + ", ".join(repr(n) for n in names))
    path = Path(out_root) / exp.name
    path.mkdir(parents=True, exist_ok=True)
    results = []
    cells: tuple = tuple(exp.tuning_set) if cfg.tuning_set else ()     # loaded with the file
    for c in chosen:
        r = tune_case(c, cfg, progress, journal_dir=path / "tuning", tuning_set=cells)
        r.pop("study", None)
        r["trace"] = [v if math.isfinite(v) else None for v in r["trace"]]
        r["history_png"] = str(_history_png(r, path / f"tuning-{safe_name(c.name)}.png"))
        r["pareto_png"] = str(_pareto_png(r, cfg, path / f"tuning-{safe_name(c.name)}-pareto.png"))
        results.append(r)
    out = {"experiment": exp.name, "tuning": to_dict(cfg), "results": results}
    strict_json(path / "tuning.json", out)
    out["file"] = str(path / "tuning.json")
    return out


def toml_snippet(result: dict) -> str:
    """The tuned gains as the lines of a case's ``controller_params`` table."""
    lines = []
    for k, v in result["tuned"].items():
        if isinstance(v, list):
            v = "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
        else:
            v = f"{v:.6g}"
        lines.append(f"{k} = {v}")
    return "\n".join(lines)
