"""What the thesis leaves open, as data: every open choice an axis of named levels, each level with
the passage of the thesis that allows it; a study of readings x work; the rule that picks the default.

A *reading* is one level on every axis of :data:`AXES`.  Its overrides reach a case in four
places: ``ismc`` (controller keys of both laws: AFISMC's config extends ISMC's), ``afismc``
(AFISMC's own keys), ``case`` (case keys: the control period, the start) and ``plus20`` (what
"+20 %" is, applied to the work that carries the thesis's +20 % only).  The first level of each
axis is the *baseline*: the reading the project shipped before this map existed (for the shared
and setup axes: whatever the work's own file says).

An experiment file's ``[readings]`` table (:class:`ReadingsConfig`) makes the study: the baseline,
the grid of the axes it crosses, every other level of the axes it tries one at a time, and the
named readings of :data:`NAMED`, each x {ISMC, AFISMC} x the work:

* the design set's cells (a sweep file with a ``[claims]`` table; a cell that runs the same case
  as another, e.g. a step's two starts, is kept once),
* Table 4.1's four rows (the cases AFISM, AFISM+20%, ISM, ISM+20% of a file),
* Fig. 4.24's steps: every height of ``step_heights_rad`` on all joints at once and on each
  joint alone (the cases AFISM and ISM of a file whose reference is a step).

:func:`analyse` reads the study's table and gives per reading: the design set's fair cells,
wins and calm cells (:func:`afismc.studies.claims.judge`), the geometric-mean and worst RMS ratio, the
Table 4.1 score (worst |log2(ours / thesis)| over the four rows) and Fig. 4.24's verdict per step
and joint (AFISMC's rise time and settling time below ISMC's and its undershoot not above).
:func:`choose` applies the rule (:data:`RULE`), stated before the study was first run, to the
design set's figures only.
"""

from __future__ import annotations

import copy
import functools
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from afismc.config import build, param, to_dict
from afismc.errors import ConfigError
from afismc.files import write_text
from afismc.plots import save_png
from afismc.sim.case import case_from_dict, merge
from afismc.sim.plant import active_joints
from afismc.studies import table as tbl
from afismc.studies import verdict
from afismc.studies.claims import judge, same_run_key
from afismc.studies.sweep import Axis, StudyPlan, chunk_runs_for

THESIS_41 = {"AFISM": 0.0001435, "AFISM+20%": 0.002188, "ISM": 0.002306, "ISM+20%": 0.004908}

#: a11 of the planar arm (Appendix 1, corrected) is 1.65 + 0.12 cos q2 + 0.04 cos(q2 + q3) + 0.04 cos q3
#: kg m^2; 20 % of its constant part, as rotor inertia of joint 1, is a11 + 20 % to within 2.4 % of
#: a11 over every configuration (a rigid body cannot change a11 alone).
A11_PLUS_20_KG_M2 = 0.2 * 1.65


@dataclass(frozen=True)
class Level:
    """One reading of an open choice: a short ``key`` (used in reading labels), what it means,
    its overrides (see the module docstring) and the passage of the thesis that allows it;
    ``departs``: no printed passage supports it (the rule's tie-break counts these)."""
    key: str
    meaning: str
    overrides: dict
    passage: str
    departs: bool = False


@dataclass(frozen=True)
class ReadingAxis:
    """An open choice: its name, scope (``afismc``: AFISMC's own law, which the rule may choose;
    ``shared``: both laws; ``setup``: the simulation), the question it answers and its levels
    (the first is the baseline)."""
    name: str
    scope: str
    question: str
    levels: tuple[Level, ...]

    def level(self, key: str) -> Level:
        for lv in self.levels:
            if lv.key == key:
                return lv
        raise ConfigError(f"reading axis {self.name!r} has no level {key!r}; allowed: "
                          + ", ".join(repr(lv.key) for lv in self.levels))


_TABLES = ("§3.2.2.2 Step 2 (Tables 3.4/3.5): \"NB (Negative Big), N(Negative), Z(zero), P(Positive), and "
           "PB(Positive Big) with the range of -0.01 to 0.01\"; no scale factor for e or ė is given")
_ERROR = ("§3.2.1 after eq. 3.51: \"The trajectory tracking error e = θa − θd and ė = θ̇a − θ̇d, where θa is the "
          "ideal or desired position and θd is the practical position\"")
_GAINS = "§3.2.2.2: FIS-2 \"gives moderate value for the gain parameter k_p and k_i\"; outputs Z, PS, PM, P, PB"

AXES: tuple[ReadingAxis, ...] = (
    ReadingAxis("fis2_scales", "afismc", "which |e| and |ė| reach the edge of FIS-2's input universe", (
        Level("0.01/0.1", "e 0.01 rad, ė 0.1 rad/s", {"afismc": {"e_scale_rad": [0.01], "de_scale_rad_s": [0.1]}},
              _TABLES + "; e at the printed range, ė ten times it", departs=True),
        Level("0.01/0.01", "e 0.01 rad, ė 0.01 rad/s: the universe as printed",
              {"afismc": {"e_scale_rad": [0.01], "de_scale_rad_s": [0.01]}}, _TABLES),
        Level("0.1/1", "e 0.1 rad, ė 1 rad/s", {"afismc": {"e_scale_rad": [0.1], "de_scale_rad_s": [1.0]}},
              _TABLES + "; scaled to the motion", departs=True),
        Level("0.3/1", "e 0.3 rad, ė 1 rad/s", {"afismc": {"e_scale_rad": [0.3], "de_scale_rad_s": [1.0]}},
              _TABLES + "; scaled to the motion", departs=True),
    )),
    ReadingAxis("fis2_sign", "afismc", "which errors FIS-2 reads", (
        Level("magnitude", "(|e|, sign(e) ė): |e| and whether it grows", {"afismc": {"fis2_sign": "magnitude"}},
              "none: the tables are printed for signed e and ė", departs=True),
        Level("project", "(e, ė), e = q − q_d", {"afismc": {"fis2_sign": "project"}},
              _ERROR + " (e = θa − θd with a = actual, d = desired)"),
        Level("thesis", "(−e, −ė), e = q_d − q", {"afismc": {"fis2_sign": "thesis"}},
              _ERROR + " (θa named the desired position)"),
    )),
    ReadingAxis("fis2_targets", "afismc", "which law gain each of Tables 3.4/3.5 schedules", (
        Level("as_named", "Table 3.4 the gain on ė, Table 3.5 the gain on e (eq. 3.53's K_p, K_i)",
              {"afismc": {"fis2_targets": "as_named"}},
              "eq. 3.53: s = ė + K_p e + K_i ∫e dξ − ė(0) − K_p e(0) (the nominal loop ë + K_p ė + K_i e = 0)"),
        Level("swapped", "Table 3.4 the gain on e, Table 3.5 the gain on ė (eq. 3.51's K_p)",
              {"afismc": {"fis2_targets": "swapped"}}, "eq. 3.51: τ0 = M0(θ)[θ̈d + K_d ė + K_p e] + N0(θ, θ̇)"),
    )),
    ReadingAxis("gain_spread", "afismc", "how FIS-2's output maps to a gain: K = K_base (1 ± spread)", (
        Level("0.5", "K_base (1 ± 0.5), PM at the base gain", {"afismc": {"spread_kp": 0.5, "spread_ki": 0.5}},
              _GAINS, departs=True),
        Level("0.25", "K_base (1 ± 0.25)", {"afismc": {"spread_kp": 0.25, "spread_ki": 0.25}}, _GAINS, departs=True),
        Level("0.9", "K_base (1 ± 0.9): Z is nearly zero", {"afismc": {"spread_kp": 0.9, "spread_ki": 0.9}},
              _GAINS + " (Z read as zero gain)", departs=True),
    )),
    ReadingAxis("sliding_surface", "afismc", "the sliding variable under scheduled gains", (
        Level("integrated", "s = ė − ė(0) + z, ż = K_p ė + K_i e at each tick's gains (eq. 3.52's integral)",
              {"afismc": {"sliding_surface": "integrated"}}, "eq. 3.52: s = s0(x) + z, ż = −[C I][ė; ...]"),
        Level("eq3.53", "eq. 3.53's closed form with each tick's gains", {"afismc": {"sliding_surface": "eq3.53"}},
              "eq. 3.53 (exact for constant gains only)"),
    )),
    ReadingAxis("gain_filter", "afismc", "whether the scheduled gains are filtered", (
        Level("loop", "first order, the nominal loop's time constant 1/√Ki_base", {"afismc": {"gain_filter": "loop"}},
              "none: Fig. 3.7 feeds FIS-2's outputs to the gains", departs=True),
        Level("none", "the raw schedule", {"afismc": {"gain_filter": "none"}},
              "Fig. 3.7: FIS-2's outputs are the gains"),
    )),
    ReadingAxis("ism_switching", "shared", "ISM's switching function (ISMC; AFISMC's is FIS-1)", (
        Level("sat", "sat(s/φ)", {}, "eqs. 3.56, 3.59, 3.60: Γ sat(S/φ)"),
        Level("sign", "sign(s)", {"ismc": {"switching": "sign"}}, "eq. 3.55: τ1 = −Γ0 sign(s), \"a discontinuous "
              "control\"; Fig. 4.5 \"Discontinues control law generator\""),
    )),
    ReadingAxis("phi", "shared", "the boundary layer φ", (
        Level("0.25", "φ = 0.25 rad/s (the files')", {}, "sat(S/φ) (eq. 3.60); no value given", departs=True),
        Level("0.05", "φ = 0.05 rad/s", {"ismc": {"phi_rad_s": [0.05]}}, "no value given", departs=True),
        Level("1", "φ = 1 rad/s", {"ismc": {"phi_rad_s": [1.0]}}, "no value given", departs=True),
    )),
    ReadingAxis("phi_rule", "shared", "whether φ is raised each tick to keep the switching loop stable", (
        Level("discrete_stability", "φ ≥ dt ‖M0⁻¹‖ Γ u'(0) each tick", {}, "none: φ is a constant in eq. 3.60",
              departs=True),
        Level("fixed", "φ as configured", {"ismc": {"phi_rule": "fixed"}}, "eq. 3.60: Γ sat(S/φ)"),
    )),
    ReadingAxis("control_period", "setup", "the control period (physics: RK4 at 1 ms)", (
        Level("1ms", "1 ms (the files')", {}, "Ch. 4: \"carried out using the Simulink feature of Matlab 2019a\"; "
              "no solver, step or sample time"),
        *(Level(f"{p}ms", f"{p} ms", {"case": {"control_period_s": p / 1000}}, "Ch. 4: no sample time given")
          for p in (5, 10, 15, 20)),
    )),
    ReadingAxis("plus_20", "setup", "what the thesis's \"+20 %\" changes", (
        Level("links+motor", "every link's mass and inertia x 1.2, motors deliver 20 % less", {},
              "Ch. 4: \"The value of disturbance applied to the parameters of the system is predefined as 20% of "
              "the input signal\""),
        Level("links", "every link's mass and inertia x 1.2 only",
              {"plus20": {"uncertainty": {"param_delta": 0.2, "input_gain_error": 0.0}}},
              "Ch. 4: \"disturbance applied to the parameters of the system\""),
        Level("a11+motor", "a11 + 20 % (rotor inertia 0.33 kg m² on joint 1), motors deliver 20 % less",
              {"plus20": {"uncertainty": {"param_delta": 0.0, "input_gain_error": -0.2},
                          "plant": {"armature_kg_m2": [A11_PLUS_20_KG_M2, 0.0, 0.0]}}},
              "Fig. 4.11: \"Inertia matrix a11 with 20% uncertainty added\"; Ch. 4 \"20% of the input signal\""),
        Level("a11", "a11 + 20 % only",
              {"plus20": {"uncertainty": {"param_delta": 0.0, "input_gain_error": 0.0},
                          "plant": {"armature_kg_m2": [A11_PLUS_20_KG_M2, 0.0, 0.0]}}},
              "Fig. 4.11: \"Inertia matrix a11 with 20% uncertainty added\""),
    )),
    ReadingAxis("start", "setup", "the initial state", (
        Level("as_file", "as each work's file says (the design set has both; Table 4.1 on the reference)", {},
              "no initial state is given"),
        Level("at_rest", "at rest on the reference, everywhere", {"case": {"start": "at_rest_on_reference"}},
              "no initial state is given"),
    )),
    ReadingAxis("base_gains", "shared", "the base gains K_p (1/s) and K_i (1/s²) of both laws", (
        Level("40/400", "K_p 40, K_i 400 (the files': ω = 20 rad/s, ζ = 1)", {},
              "§3.2.1: K_p, K_i \"(nxn) diagonal matrices which ensure the stability\"; no values", departs=True),
        Level("20/100", "K_p 20, K_i 100 (ω = 10 rad/s)", {"ismc": {"kp_per_s": [20.0], "ki_per_s2": [100.0]}},
              "no values", departs=True),
        Level("30/100", "K_p 30, K_i 100 (ω = 10 rad/s, ζ = 1.5)", {"ismc": {"kp_per_s": [30.0], "ki_per_s2": [100.0]}},
              "no values", departs=True),
    )),
    ReadingAxis("gamma", "shared", "the switching gain Γ (N m)", (
        Level("20", "Γ = 20 N m (the files')", {}, "eq. 3.55: \"a positive constant gain Γ0\"; no value", departs=True),
        Level("15", "Γ = 15 N m", {"ismc": {"gamma_nm": [15.0]}}, "no value", departs=True),
    )),
    ReadingAxis("belief", "setup", "the controllers' model of the arm", (
        Level("as_file", "as each work's file says (corrected: Appendix 1 with its errata fixed)", {},
              "Appendix 1 (printed with errors: the docs' Errata page)"),
        Level("as_printed", "Appendix 1 exactly as printed", {"case": {"belief": "as_printed"}},
              "Appendix 1: a11 ... b3 as printed"),
    )),
    ReadingAxis("t41_amplitude", "setup", "Table 4.1's reference amplitude (its sine: 0.5, 0.4, 0.3 rad)", (
        Level("x1", "as experiments/table4_1.toml", {}, "Ch. 4: sine input, no amplitude given"),
        *(Level(f"x{k:g}", f"x {k:g}", {"table4_1": {"reference": {"amplitude_rad": [0.5 * k, 0.4 * k, 0.3 * k]}}},
                "Ch. 4: no amplitude given") for k in (0.5, 2.0, 4.0)),
    )),
    ReadingAxis("t41_frequency", "setup", "Table 4.1's reference frequency (its sine: 0.2, 0.25, 0.3 Hz)", (
        Level("x1", "as experiments/table4_1.toml", {}, "Ch. 4: sine input, no frequency given"),
        *(Level(f"x{k:g}", f"x {k:g}", {"table4_1": {"reference": {"frequency_hz": [0.2 * k, 0.25 * k, 0.3 * k]}}},
                "Ch. 4: no frequency given") for k in (0.5, 2.0)),
    )),
)
AXIS = {a.name: a for a in AXES}

#: readings named for what they are (departures from the baseline, axis -> level key)
NAMED = {
    "2019-literal": {"sliding_surface": "eq3.53", "phi_rule": "fixed", "fis2_sign": "project", "gain_filter": "none"},
}

#: the rule that picks the default reading, fixed before the study was first run (2026-12-15)
RULE = ("Candidates: every reading of the study that departs from the baseline on AFISMC's own axes only "
        "(scope afismc). Keep those that, on the design set, (1) never diverge, (2) are calm in every fair cell "
        "(AFISMC's chattering <= max_chattering_ratio x ISMC's) and (3) do not make a cell unfair that ISMC "
        "alone keeps fair (AFISMC saturating more than max_saturation of the time where ISMC does not). The "
        "default is the one with the most design-set wins (AFISMC's RMS <= ISMC's in a fair cell); ties go to "
        "the reading with the fewest departures from the printed text (levels marked departs), then to the "
        "lower geometric-mean RMS ratio on the design set. Only the design set counts: not Table 4.1, not "
        "Fig. 4.24, not the claims matrix.")


@dataclass(frozen=True)
class ReadingsConfig:
    """The ``[readings]`` table: the work, which readings to try, and the rule's thresholds (:data:`RULE`)."""
    design: str = param("design_set.toml", doc="a sweep file with a [claims] table (beside this file): its "
                        "cells are the design set, where the rule is applied")
    table4_1: str = param("table4_1.toml", doc="a file with cases AFISM, AFISM+20%, ISM, ISM+20%: Table 4.1's rows")
    steps: str = param("step_compare.toml", doc="a file with cases AFISM and ISM whose reference is a step: Fig. 4.24")
    work: tuple[str, ...] = param(("design", "table4_1", "steps"), doc="which of the three to run: design, "
                                  "table4_1, steps (the rule needs the design set)")
    step_heights_rad: tuple[float, ...] = param((0.05, 0.1), gt=0.0, le=1.0, doc="Fig. 4.24's step heights, "
                                                "each on all joints at once and on each joint alone, rad")
    base: dict[str, str] | None = param(None, doc="a table of levels every reading of this study starts from "
                                        "(axis = level key), e.g. the default reading's; none: the baseline")
    grid: tuple[str, ...] = param(("fis2_scales", "fis2_sign", "fis2_targets", "gain_filter"), empty_ok=True,
                                  doc="axes crossed with each other (every level; the others at the baseline)")
    one_at_a_time: tuple[str, ...] = param(tuple(a.name for a in AXES), empty_ok=True,
                                           doc="axes whose every other level is tried alone, from the baseline")
    max_saturation: float = param(0.05, ge=0.0, le=1.0, doc="fair: neither law saturates more than this "
                                  "fraction of samples, 1")
    max_chattering_ratio: float = param(1.5, gt=0.0, doc="calm: AFISMC's chattering <= this x ISMC's, 1")


#: the most readings a grid may cross (checked from the axes' sizes before anything is built)
MAX_GRID = 20_000


def readings_from_dict(data: dict, where: str) -> ReadingsConfig:
    cfg = build(ReadingsConfig, data, where=where, prefix="readings.")
    size = math.prod(len(AXIS[a].levels) for a in cfg.grid if a in AXIS)
    if size > MAX_GRID:
        raise ConfigError(f"{where}: key 'readings.grid' crosses {size:,} readings; allowed: at most {MAX_GRID:,} "
                          "(cross fewer axes, and try the others one at a time)")
    for w in cfg.work:
        if w not in ("design", "table4_1", "steps"):
            raise ConfigError(f"{where}: key 'readings.work' names {w!r}; allowed: 'design', 'table4_1', 'steps'")
    if cfg.base is not None and not (isinstance(cfg.base, dict) and all(isinstance(v, str) for v in cfg.base.values())):
        raise ConfigError(f"{where}: key 'readings.base' must be a table of axis = level key (strings)")
    for name, key in (cfg.base or {}).items():
        if name not in AXIS:
            raise ConfigError(f"{where}: key 'readings.base.{name}' is not a reading axis; allowed: "
                              + ", ".join(repr(a) for a in AXIS))
        try:
            AXIS[name].level(key)
        except ConfigError as exc:
            raise ConfigError(f"{where}: key 'readings.base.{name}': {exc}") from None
    for key in ("grid", "one_at_a_time"):
        for name in getattr(cfg, key):
            if name not in AXIS:
                raise ConfigError(f"{where}: key 'readings.{key}' names {name!r}, not a reading axis; allowed: "
                                  + ", ".join(repr(a) for a in AXIS))
    return cfg


def label(choice: dict) -> str:
    """A reading's name: its departures from the baseline, ``axis=level; ...``, or ``baseline``."""
    return "; ".join(f"{a}={choice[a]}" for a in AXIS if a in choice) or "baseline"


def readings(cfg: ReadingsConfig) -> list[tuple[str, dict]]:
    """(label, {axis: level key}) of every reading the study runs, the baseline first, each once."""
    out: dict[str, dict] = {}

    def add(choice: dict) -> None:
        choice = {a: k for a, k in {**(cfg.base or {}), **choice}.items() if k != AXIS[a].levels[0].key}
        out.setdefault(label(choice), choice)
    add({})
    for combo in itertools.product(*(AXIS[a].levels for a in cfg.grid)):
        add({a: lv.key for a, lv in zip(cfg.grid, combo)})
    for a in cfg.one_at_a_time:
        for lv in AXIS[a].levels[1:]:
            add({a: lv.key})
    for name, choice in NAMED.items():
        out[name] = {a: k for a, k in choice.items() if k != AXIS[a].levels[0].key}
    return list(out.items())


def apply(choice: dict, case: dict, controller: str, work: "Work") -> dict:
    """A case table (``to_dict`` of a case) under a reading: every axis at the chosen level, or at its
    first.  ``controller`` is "ISMC" or "AFISMC"; a level's ``plus20`` overrides reach the work that
    carries the thesis's +20 % only, its ``table4_1`` overrides Table 4.1's works only."""
    d = copy.deepcopy(case)
    for a in AXES:
        o = a.level(choice.get(a.name, a.levels[0].key)).overrides
        d["controller_params"] = merge(d["controller_params"], o.get("ismc", {}))
        if controller == "AFISMC":
            d["controller_params"] = merge(d["controller_params"], o.get("afismc", {}))
        d = merge(d, o.get("case", {}))
        if work.kind == "table4_1":
            d = merge(d, o.get("table4_1", {}))
        if work.plus20:
            d = merge(d, o.get("plus20", {}))
    return d


@dataclass(frozen=True)
class Work:
    """One piece of work every reading runs: a label, its kind ("design", "table4_1" or "step"),
    the ISMC and AFISMC case tables, and whether it carries the thesis's +20 %."""
    label: str
    kind: str
    cases: dict
    plus20: bool = False


def _named_cases(load, path: Path, names: tuple[str, ...], key: str, where: str) -> dict:
    """The cases ``names`` of the experiment file ``path`` (a ConfigError naming the key if one is missing)."""
    by = {c.name: c for c in load(path).cases}
    for n in names:
        if n not in by:
            raise ConfigError(f"{where}: key 'readings.{key}' = {path.name!r} has no case {n!r}; it needs cases "
                              + ", ".join(repr(x) for x in names))
    return {n: by[n] for n in names}


def works(cfg: ReadingsConfig, base: Path, where: str, load) -> list[Work]:
    """The design set's cells (each distinct run once), Table 4.1's two settings and Fig. 4.24's steps;
    ``load`` reads an experiment file (:func:`afismc.experiment.load_experiment`, which imports this
    module), the named files being beside ``base``."""
    out = []
    if "design" in cfg.work:
        out += _design_works(load(base / cfg.design), cfg, where)
    if "table4_1" in cfg.work:
        t41 = {k: to_dict(c) for k, c in _named_cases(load, base / cfg.table4_1, tuple(THESIS_41), "table4_1",
                                                        where).items()}
        out.append(Work("Table 4.1", "table4_1", {"ISMC": t41["ISM"], "AFISMC": t41["AFISM"]}))
        out.append(Work("Table 4.1 +20 %", "table4_1", {"ISMC": t41["ISM+20%"], "AFISMC": t41["AFISM+20%"]}, True))
    if "steps" in cfg.work:
        out += _step_works(load, cfg, base, where)
    return out


def _design_works(design, cfg: ReadingsConfig, where: str) -> list[Work]:
    plan, claims = design.study, design.claims
    if plan is None or claims is None:
        raise ConfigError(f"{where}: key 'readings.design' = {cfg.design!r} must be a sweep with a [claims] table")
    out = []
    cells: dict[tuple, dict] = {}
    for c in range(len(plan.cells)):
        lab = plan.labels(c * plan.runs)
        ctrl = lab.pop(claims.axis)
        if ctrl in (claims.subject, claims.baseline):
            cells.setdefault(tuple(lab.items()), {})[ctrl] = plan.cells[c]
    seen = set()
    for key, by in cells.items():
        same = same_run_key(by[claims.subject])
        if same in seen:
            continue
        seen.add(same)
        out.append(Work("design: " + ", ".join(v for _, v in key), "design",
                        {"ISMC": to_dict(by[claims.baseline]), "AFISMC": to_dict(by[claims.subject])}))
    return out


def _step_works(load, cfg: ReadingsConfig, base: Path, where: str) -> list[Work]:
    out = []
    step_cases = _named_cases(load, base / cfg.steps, ("AFISM", "ISM"), "steps", where)
    if any(c.reference.kind != "step" for c in step_cases.values()):
        raise ConfigError(f"{where}: key 'readings.steps' = {cfg.steps!r}: its cases' reference must be a step")
    n = len(active_joints(step_cases["ISM"].plant))
    steps = {k: to_dict(c) for k, c in step_cases.items()}
    for h in cfg.step_heights_rad:
        for j in (None, *range(n)):
            height = [h] * n if j is None else [h if i == j else 0.0 for i in range(n)]
            what = "all joints" if j is None else f"joint {j + 1}"
            out.append(Work(f"step {h:g} rad, {what}", "step",
                            {c: merge(steps[s], {"reference": {"height_rad": height}})
                             for c, s in (("ISMC", "ISM"), ("AFISMC", "AFISM"))}))
    return out


def readings_plan(name: str, cfg: ReadingsConfig, base: Path, where: str, load) -> StudyPlan:
    """The study: reading x controller (ISMC, AFISMC) x work.  Each reading is built fully on the
    first work and on the +20 % work, each work fully under the baseline; the rest are checked by
    key, type and range (the same tables, combined)."""
    load = functools.lru_cache(maxsize=None)(load)          # each named file read once
    ws = works(cfg, base, where, load)
    rs = readings(cfg)
    # the design set's own study seed, so that its cells are its runs (encoder noise is drawn from it)
    seed = load(base / cfg.design).study.seed if "design" in cfg.work else 0
    cells = []
    for r_i, (r_label, choice) in enumerate(rs):
        for ctrl in ("ISMC", "AFISMC"):
            for w_i, w in enumerate(ws):
                d = apply(choice, w.cases[ctrl], ctrl, w)
                d["name"] = f"{name}[reading={r_label}, controller={ctrl}, work={w.label}]"
                cells.append(case_from_dict({}, d, where=f"{where}: reading {r_label!r}, {ctrl}, {w.label!r}",
                                            check=r_i == 0 or w_i == 0 or w.plus20))
    axes = (Axis("reading", tuple(r for r, _ in rs)), Axis("controller", ("ISMC", "AFISMC")),
            Axis("work", tuple(w.label for w in ws)))
    return StudyPlan(name, "sweep", "readings", axes, tuple(cells), 1, seed, 0,
                     chunk_runs_for(0, cells[0], len(cells)))


# --- the analysis ---------------------------------------------------------------------------------

def _geo(x) -> float | None:
    x = [v for v in x if v is not None and v > 0]
    return float(np.exp(np.mean(np.log(x)))) if x else None


def _moving_joints(case) -> list[int]:
    """The joints a step case moves (0-based): those whose step height is not 0, on the arm's own
    joints (the plan's first reading and controller hold every work's case)."""
    n = len(active_joints(case.plant))
    heights = np.broadcast_to(np.asarray(case.reference.height_rad, dtype=float), (n,))
    return [j for j in range(n) if heights[j] != 0.0]


def _step_verdicts(s: dict, b: dict, moving: list[int]) -> dict:
    """Fig. 4.24 on one step: per moving joint, AFISMC's (s) and ISMC's (b) figures and whether
    AFISMC's rise and settling times are lower and its undershoot not higher."""
    joints = {}
    for j in moving:
        fig = {k: (s[k][j] if s[k] else None, b[k][j] if b[k] else None)
               for k in ("rise_time_s", "settling_time_s", "undershoot_pct", "overshoot_pct")}

        def lower(k, strict=True):
            a, c = fig[k]
            if a is None:
                return False
            return c is None or (a < c if strict else a <= c)
        joints[str(j + 1)] = {"afismc": {k: v[0] for k, v in fig.items()}, "ismc": {k: v[1] for k, v in fig.items()},
                              "holds": bool(s["ok"] and b["ok"] and lower("rise_time_s") and lower("settling_time_s")
                                            and lower("undershoot_pct", strict=False))}
    return {"joints": joints, "holds": all(v["holds"] for v in joints.values())}


COLUMNS = ("rms_rad", "chattering_nm_per_s", "saturation_fraction", "ok", "rise_time_s", "settling_time_s",
           "undershoot_pct", "overshoot_pct")


def analyse(plan: StudyPlan, cfg: ReadingsConfig, out: Path) -> dict:
    """Every reading's figures from the study's table in ``out``; the rule's choice; written to
    ``readings.json``, ``readings.md`` and the map ``readings.png`` there."""
    t = tbl.read(out, ["reading", "controller", "work", *COLUMNS]).to_pydict()
    by: dict = {}
    for i in range(len(t["reading"])):
        by.setdefault(t["reading"][i], {}).setdefault(t["work"][i], {})[t["controller"][i]] = \
            {k: t[k][i] for k in COLUMNS}
    kinds = {w: ("design" if w.startswith("design: ") else "table4_1" if w.startswith("Table 4.1")
                 else "step") for w in plan.axes[2].labels}
    choices = dict(readings(cfg))                  # what built the plan's reading axis
    works = plan.axes[2].labels
    moving = {w: _moving_joints(plan.cells[i]) for i, w in enumerate(works) if kinds[w] == "step"}
    result = {"config": to_dict(cfg), "rule": RULE, "axes": axes_table(), "readings": []}
    for r_label in plan.axes[0].labels:
        runs = by.get(r_label, {})
        design = [judge(runs[w].get("AFISMC"), runs[w].get("ISMC"), cfg.max_saturation, cfg.max_chattering_ratio)
                  | {"work": w, "afismc_unfair_alone": _unfair_alone(runs[w], cfg.max_saturation),
                     "diverged": not (runs[w]["AFISMC"]["ok"] and runs[w]["ISMC"]["ok"])}
                  for w in runs if kinds[w] == "design"]
        fair = [c for c in design if c["fair"]]
        ratios = [c["rms_ratio"] for c in fair]
        wtl = verdict.compare([runs[c["work"]]["AFISMC"]["rms_rad"] for c in fair],
                              [runs[c["work"]]["ISMC"]["rms_rad"] for c in fair], [str(c["work"]) for c in fair])
        del wtl["outcomes"]
        t41, t41_chat, t41_sat = {}, {}, {}
        for w, row_a, row_i in (("Table 4.1", "AFISM", "ISM"), ("Table 4.1 +20 %", "AFISM+20%", "ISM+20%")):
            for row, ctrl in ((row_a, "AFISMC"), (row_i, "ISMC")):
                m = runs.get(w, {}).get(ctrl)
                ok = bool(m and m["ok"])
                t41[row] = m["rms_rad"] if ok else None
                t41_chat[row] = m["chattering_nm_per_s"] if ok else None
                t41_sat[row] = m["saturation_fraction"] if ok else None
        score = (max(abs(math.log2(float(t41[r] or 0.0) / THESIS_41[r])) for r in THESIS_41)
                 if all(t41[r] for r in THESIS_41) else None)
        steps = {}
        for w in runs:
            if kinds[w] == "step":
                steps[w] = _step_verdicts(runs[w]["AFISMC"], runs[w]["ISMC"], moving[w])
        choice = choices[r_label]
        result["readings"].append({
            "reading": r_label, "choice": choice,
            "scope": sorted({AXIS[a].scope for a in choice}) or ["baseline"],
            "departures_from_print": sum(AXIS[a].level(choice.get(a, AXIS[a].levels[0].key)).departs for a in AXIS),
            "design": {"cells": len(design), "fair": len(fair), "wins": sum(c["win"] for c in fair),
                       "calm": sum(c["calm"] for c in fair), "diverged": sum(c["diverged"] for c in design),
                       "afismc_unfair_alone": sum(c["afismc_unfair_alone"] for c in design),
                       "geomean_rms_ratio": _geo(ratios), "worst_rms_ratio": max(ratios) if ratios else None,
                       "verdict": wtl},
            "table4_1": {"rms_rad": t41, "chattering_nm_per_s": t41_chat, "saturation_fraction": t41_sat,
                         "score": score},
            "fig4_24": steps,
            "fig4_24_holds": {w: v["holds"] for w, v in steps.items()}})
    result["choice"] = choose(result)
    write_text(out / "readings.json", json.dumps(result, indent=2, allow_nan=False, ensure_ascii=False))
    write_text(out / "readings.md", markdown(result))
    map_figure(result, out / "readings.png")
    return result


def _unfair_alone(runs: dict, max_saturation: float) -> bool:
    a, i = runs.get("AFISMC"), runs.get("ISMC")
    return bool(a and i and i["saturation_fraction"] is not None and a["saturation_fraction"] is not None
                and i["saturation_fraction"] <= max_saturation < a["saturation_fraction"])


def choose(result: dict) -> dict:
    """The rule (:data:`RULE`) on the design set's figures: the default reading, and why."""
    if not any(r["design"]["cells"] for r in result["readings"]):
        return {"reading": None, "candidates": 0, "kept": 0, "why": "no design set in this study"}
    cand = [r for r in result["readings"] if r["scope"] in (["afismc"], ["baseline"])]
    kept = [r for r in cand if r["design"]["diverged"] == 0 and r["design"]["calm"] == r["design"]["fair"]
            and r["design"]["afismc_unfair_alone"] == 0]
    if not kept:
        return {"reading": None, "candidates": len(cand), "kept": 0}
    best = min(kept, key=lambda r: (-r["design"]["wins"], r["departures_from_print"],
                                    r["design"]["geomean_rms_ratio"] or math.inf))
    strict = min(kept, key=lambda r: (-r["design"]["verdict"]["wins"], r["departures_from_print"],
                                      r["design"]["geomean_rms_ratio"] or math.inf))
    return {"reading": best["reading"], "choice": best["choice"], "candidates": len(cand), "kept": len(kept),
            "by_strict_wins": strict["reading"],
            "design": best["design"], "runner_up": [r["reading"] for r in sorted(
                kept, key=lambda r: (-r["design"]["wins"], r["departures_from_print"],
                                     r["design"]["geomean_rms_ratio"] or math.inf))[1:4]]}


def is_default(axis: ReadingAxis, i: int) -> bool:
    """Whether level i of ``axis`` is what the package does by default: for AFISMC's own axes, the
    level whose keys equal AFISMC's config defaults; for the others, the first (each file's own)."""
    from afismc.controllers.afismc import AFISMCConfig

    if axis.scope != "afismc":
        return i == 0
    defaults = to_dict(AFISMCConfig())
    return all(defaults.get(k) == v for k, v in axis.levels[i].overrides.get("afismc", {}).items())


def axes_table() -> list[dict]:
    """Every open choice and its levels with their passages (``afismc list --readings``)."""
    return [{"axis": a.name, "scope": a.scope, "question": a.question, "level": lv.key, "baseline": i == 0,
             "default": is_default(a, i), "meaning": lv.meaning, "passage": lv.passage, "departs": lv.departs}
            for a in AXES for i, lv in enumerate(a.levels)]


def _g(x, d=3):
    return "—" if x is None else f"{x:.{d}g}"


def markdown(result: dict) -> str:
    c = result["choice"]
    lines = ["# The thesis's claims as a map over readings", "", f"Rule: {result['rule']}", "",
             f"Chosen by the rule: **{c['reading']}** ({c['kept']} of {c['candidates']} candidates kept).", "",
             "| reading | design at or below / fair | wins / ties / losses | calm | geo-mean RMS ratio | worst | "
             "Table 4.1 score | Fig. 4.24 holds on |", "|---|---|---|---|---|---|---|---|"]
    for r in result["readings"]:
        d = r["design"]
        v = d.get("verdict") or {"wins": "—", "ties": "—", "losses": "—"}
        held = [w for w, v in r["fig4_24_holds"].items() if v]
        lines.append(f"| {r['reading']} | {d['wins']} / {d['fair']} | {v['wins']} / {v['ties']} / {v['losses']} | "
                     f"{d['calm']} | {_g(d['geomean_rms_ratio'])} | "
                     f"{_g(d['worst_rms_ratio'])} | {_g(r['table4_1']['score'])} | "
                     f"{len(held)} of {len(r['fig4_24_holds'])} steps |")
    return "\n".join(lines) + "\n"


#: the most readings the map draws (the best by design-set wins, or by Table 4.1 score without a design set)
MAP_ROWS = 80


def map_figure(result: dict, path: Path) -> Path:
    """The map: one row per reading; columns the design set's win share and calm share, the geo-mean
    RMS ratio, Table 4.1's score and Fig. 4.24's verdict on every step (green: the claim holds)."""
    from matplotlib.colors import ListedColormap

    from afismc.plots import subplots

    design = any(r["design"]["cells"] for r in result["readings"])
    rs = sorted(result["readings"], key=lambda r: (-(r["design"]["wins"] / max(r["design"]["fair"], 1)),
                                                   r["reading"]) if design else
                (r["table4_1"]["score"] if r["table4_1"]["score"] is not None else math.inf, r["reading"]))
    shown = rs[:MAP_ROWS]
    rs = shown + [r for r in rs if r["reading"] in ("baseline", result["choice"].get("reading")) and r not in shown]
    steps = list(rs[0]["fig4_24_holds"]) if rs else []
    n = len(rs)
    fig, axes = subplots(1, 5, figsize=(20, 1.6 + 0.19 * n), sharey=True,
                         gridspec_kw={"width_ratios": [1, 1, 1, 1, max(2, len(steps) // 2)]})
    ylab = [("► " if r["reading"] == result["choice"]["reading"] else "") + r["reading"] for r in rs]
    cols = [("design wins / fair", [r["design"]["wins"] / max(r["design"]["fair"], 1) for r in rs], "RdYlGn", (0, 1)),
            ("design calm / fair", [r["design"]["calm"] / max(r["design"]["fair"], 1) for r in rs], "RdYlGn", (0, 1)),
            ("log2 geo-mean RMS ratio", [math.log2(r["design"]["geomean_rms_ratio"] or 1) for r in rs], "RdYlGn_r",
             (-1, 1)),
            ("Table 4.1 score (log2)", [r["table4_1"]["score"] or 20 for r in rs], "RdYlGn_r", (0, 12))]
    for ax, (title, vals, cmap, lim) in zip(axes, cols):
        v = np.array(vals, dtype=float)[:, None]
        ax.imshow(v, aspect="auto", cmap=cmap, vmin=lim[0], vmax=lim[1])
        for i, x in enumerate(v[:, 0]):
            ax.text(0, i, f"{x:.2f}", ha="center", va="center", fontsize=6)
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
    held = np.array([[float(r["fig4_24_holds"].get(w, False)) for w in steps] for r in rs]).reshape(n, len(steps))
    if steps:
        axes[4].imshow(held, aspect="auto", cmap=ListedColormap(["#d73027", "#1a9850"]), vmin=0, vmax=1)
        axes[4].set_xticks(range(len(steps)), [w.replace("step ", "") for w in steps], rotation=60, ha="right",
                           fontsize=6)
    else:
        axes[4].set_visible(False)
    axes[4].set_title("Fig. 4.24 claim holds (green)", fontsize=8)
    axes[0].set_yticks(range(n), ylab, fontsize=6)
    more = len(result["readings"]) - n
    fig.suptitle("The thesis's claims over readings of what it leaves open (► the rule's default)"
                 + (f"; the best {MAP_ROWS} of {len(result['readings'])} by "
                    + ("design-set wins" if design else "Table 4.1 score") + ", the baseline and the default"
                    if more > 0 else ""), fontsize=10)
    fig.subplots_adjust(left=0.3, right=0.99, top=1 - 0.6 / fig.get_figheight(), bottom=1.2 / fig.get_figheight(),
                        wspace=0.08)
    return save_png(fig, path, 80)
