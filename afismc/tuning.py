"""One tuning procedure for every controller of a comparison (an experiment file's ``[tuning]``).

The procedure, the same for all: random search with a fixed budget of runs on a *tuning*
reference (different from the evaluation one), from a seeded generator, minimising one metric
(by default the joint RMS error).  Candidate 0 is the case's own gains; the others draw every
tunable gain independently:

* gains (``kp*``, ``ki*``, ``kd*``, ``gamma*``): log-uniform within [start / spread, start x spread]
  (``spread`` = 10 by default), one value shared by all joints (the start's first element);
* fractional orders (``lambda_order``, ``mu_order``): uniform within [0.5, 1.5].

A run that diverges or saturates more than ``max_saturation`` of its samples scores infinity.
The result is the best candidate's controller parameters, to be written into the experiment file
(with the procedure, budget and seed stated there).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import references
from .config import ConfigError, build, param, to_dict
from .case import CaseConfig
from .simulate import run_case

GAIN_PREFIXES = ("kp", "ki", "kd", "gamma")
ORDER_FIELDS = ("lambda_order", "mu_order")


@dataclass(frozen=True)
class TuningConfig:
    """The ``[tuning]`` table: which cases, how many runs each, on which reference."""
    cases: tuple[str, ...] = param(("",), doc="names of the cases to tune (each gets the same budget)")
    budget: int = param(48, ge=1, le=10_000, doc="runs per case, the start included")
    seed: int = param(0, ge=0, doc="seed of the search")
    duration_s: float = param(3.0, gt=0.0, le=600.0, doc="length of each tuning run, s")
    spread: float = param(10.0, gt=1.0, doc="gains drawn within [start / spread, start x spread], 1")
    objective: str = param("rms_rad", doc="the metric minimised (a key of afismc.metrics.ALL_METRICS)")
    max_saturation: float = param(0.05, ge=0.0, le=1.0,
                                  doc="runs saturating more than this fraction of samples score inf, 1")
    reference: Any = param(None, doc="the tuning reference (a reference table with its kind), required")


def tuning_from_dict(data: dict, where: str) -> TuningConfig:
    ref = data.get("reference")
    if not isinstance(ref, dict):
        raise ConfigError(f"{where}: key 'tuning.reference' must be a reference table (the tuning reference)")
    kind = ref.get("kind", "ramp")
    if kind not in references.REFERENCE_KINDS:
        raise ConfigError(f"{where}: key 'tuning.reference.kind' = {kind!r} is not allowed; allowed: "
                          + ", ".join(repr(k) for k in references.REFERENCE_KINDS))
    ref_cfg = build(references.REFERENCE_KINDS[kind], ref, where=where, prefix="tuning.reference.")
    cfg = build(TuningConfig, {k: v for k, v in data.items() if k != "reference"}, where=where, prefix="tuning.")
    return dataclasses.replace(cfg, reference=ref_cfg)


def _tunable(params) -> dict[str, str]:
    """Field name -> 'gain' or 'order' for the tunable fields of a controller config."""
    out = {}
    for f in dataclasses.fields(params):
        if f.name in ORDER_FIELDS:
            out[f.name] = "order"
        elif f.name.startswith(GAIN_PREFIXES) and isinstance(getattr(params, f.name), tuple):
            out[f.name] = "gain"
    return out


def candidates(params, budget: int, spread: float, rng: np.random.Generator) -> list:
    """The budget's controller configs: the start, then random draws (see the module docstring)."""
    fields = _tunable(params)
    out = [params]
    for _ in range(budget - 1):
        changes = {}
        for name, kind in fields.items():
            start = getattr(params, name)
            if kind == "order":
                changes[name] = float(rng.uniform(0.5, 1.5))
            else:
                base = float(start[0])
                if base <= 0.0:
                    changes[name] = start
                    continue
                changes[name] = (float(base * math.exp(rng.uniform(-math.log(spread), math.log(spread)))),)
        out.append(dataclasses.replace(params, **changes))
    return out


def score(case: CaseConfig, objective: str, max_saturation: float) -> tuple[float, dict]:
    res = run_case(case)
    m = res.metrics
    if not res.ok or m.get("saturation_fraction", 0.0) > max_saturation or objective not in m:
        return math.inf, m
    value = float(m[objective])
    return (value if math.isfinite(value) else math.inf), m


def tune_case(case: CaseConfig, cfg: TuningConfig, progress=None) -> dict:
    """Random search for one case; returns the best parameters and the trace."""
    rng = np.random.default_rng([cfg.seed, sum(map(ord, case.name))])
    trial_case = dataclasses.replace(case, reference=cfg.reference, duration_s=cfg.duration_s, thesis=None)
    best = (math.inf, None, None)
    trace = []
    for i, params in enumerate(candidates(case.controller_params, cfg.budget, cfg.spread, rng)):
        value, m = score(dataclasses.replace(trial_case, controller_params=params), cfg.objective,
                         cfg.max_saturation)
        trace.append(value)
        if value < best[0]:
            best = (value, params, m)
        if progress is not None:
            progress(case.name, i + 1, cfg.budget, best[0])
    value, params, _ = best
    if params is None:
        raise ConfigError(f"tuning {case.name}: every one of the {cfg.budget} candidates diverged or saturated")
    tuned = {k: v for k, v in to_dict(params).items() if k in _tunable(params)}
    return {"case": case.name, "controller": case.controller, "objective": cfg.objective,
            "start_value": trace[0], "best_value": value, "best_index": trace.index(value),
            "tuned": tuned, "trace": trace}


def tune_experiment(exp, cfg: TuningConfig, out_root: Path = Path("runs"), progress=None) -> dict:
    """Tune the cases of experiment ``exp`` (an :class:`afismc.experiment.Experiment`) that ``cfg`` names."""
    names = [c.name for c in exp.cases]
    chosen = [c for c in exp.cases if c.name in cfg.cases]
    missing = [n for n in cfg.cases if n not in names]
    if missing:
        raise ConfigError(f"{exp.path}: tuning.cases names {missing[0]!r}, not a case; allowed: "
                          + ", ".join(repr(n) for n in names))
    results = [tune_case(c, cfg, progress) for c in chosen]
    out = {"experiment": exp.name, "tuning": to_dict(cfg), "results": results}
    path = Path(out_root) / exp.name
    path.mkdir(parents=True, exist_ok=True)
    (path / "tuning.json").write_text(json.dumps(out, indent=2, default=float))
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
