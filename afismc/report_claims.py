"""The report's sections on AFISMC's claim beyond the thesis's setup, each measured when written.

* the claims matrix (``experiments/claims.toml``) with the default reading and with the
  2019-literal one, its counts, the ablation and the heat maps;
* the cause of FIS-2's chattering, isolated one mechanism at a time on one transient cell;
* the switching loop's discrete stability over every configuration of the arm;
* Table 4.1 in magnitude: the search over the choices the thesis leaves unstated
  (``experiments/table4_1_search.toml``), its best setups and their sensitivity.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import duckdb
import numpy as np

from . import claims as claims_mod
from .beliefs import make_belief
from .case import case_from_dict
from .controllers import Context, make_controller
from .controllers.afismc import READING_2019_LITERAL, READING_DEFAULT
from .experiment import load_experiment
from .simulate import run_case
from .study import run_study

THESIS_41 = {"AFISM": 0.0001435, "AFISM+20%": 0.002188, "ISM": 0.002306, "ISM+20%": 0.004908}


def _g(x, d=3):
    return "—" if x is None else f"{x:.{d}g}"


def run_claims(experiments_dir: Path, runs_dir: Path, name: str = "claims") -> dict:
    """The matrix with the default reading and with the 2019-literal one: {reading: claims}."""
    exp = load_experiment(experiments_dir / f"{name}.toml")
    out = {}
    for reading, plan in (("default", exp.study),
                          ("2019-literal", exp.study.with_controller_params(READING_2019_LITERAL,
                                                                            f"{name}_2019_literal"))):
        run_study(plan, runs_dir, fresh=True, description=exp.description)
        out[reading] = claims_mod.analyse(plan, exp.claims, runs_dir / plan.experiment)
    return out


def _counts_line(c: dict, label: str) -> str:
    fair = max(c["fair"], 1)
    return (f"| {label} | {c['fair']} | {c['wins']} ({c['wins'] / fair:.0%}) | {c['calm']} ({c['calm'] / fair:.0%}) | "
            + " | ".join(f"{v['wins_vs_baseline']}" for v in c["ablation"].values()) + " |")


def claims_section(res: dict, design: dict, runs_dir: Path, out_dir: Path) -> list[str]:
    d, lit = res["default"], res["2019-literal"]
    cfg = d["config"]
    fair = [c for c in d["cells"] if c.get("fair")]
    rms = np.array([c["rms_ratio"] for c in fair])
    chat = np.array([c["chattering_ratio"] for c in fair])
    ties = int(np.sum(np.abs(rms - 1) <= 0.01))
    shutil.copy(runs_dir / "claims" / "claims.png", out_dir / "claims_heatmaps.png")
    shutil.copy(runs_dir / "claims" / "claims.md", out_dir / "claims.md")
    shutil.copy(runs_dir / "claims" / "claims.json", out_dir / "claims.json")
    abl = list(d["counts"]["ablation"])
    lines = ["## AFISMC beyond the thesis's setup: the claims matrix", "",
             "`experiments/claims.toml` (a sweep; `afismc run experiments/claims.toml`): 12 references (ramp, sine, "
             "step, quintic, straight line and circle through IK, each at two speeds), 2 starts (on the reference, "
             "at rest on it), 6 uncertainties (none, the thesis's +20 %, link 3 +50 %, a 1 Hz sine disturbance of "
             "1.5 N·m, encoder noise, joint friction), 4 s each, corrected belief; ISMC, AFISMC, AFISMC with FIS-1 "
             "only and with FIS-2 only, SMC and CTC. One parameter set for all (Table 4.1's base gains), nothing "
             f"tuned per cell. A cell is fair when neither AFISMC nor ISMC saturates more than "
             f"{cfg['max_saturation']:.0%} of the time; a reference that starts at rest (step, quintic, line) gives "
             "the same run from either start, counted once.", "",
             "| reading | fair cells | AFISMC RMS ≤ ISMC | AFISMC chattering ≤ 1.5 × ISMC | "
             + " | ".join(f"{a} RMS ≤ ISMC" for a in abl) + " |", "|---|---|---|---|" + "---|" * len(abl),
             _counts_line(lit["counts"], "2019-literal (before)"), _counts_line(d["counts"], "default (now)"), "",
             f"With the default reading AFISMC's chattering stays within {chat.max():.2f} × ISMC's in every fair "
             f"cell (the goal: 1.5 ×; before, up to {max(c['chattering_ratio'] for c in lit['cells'] if c.get('fair')):.0f} ×). "
             f"Its RMS is at or below ISMC's in **{d['counts']['wins']} of {d['counts']['fair']}** fair cells, short of "
             f"the goal of 90 %; in {ties} cells the two are within 1 % of each other. The RMS ratio AFISMC / ISMC "
             f"has a geometric mean of {np.exp(np.mean(np.log(rms))):.3f}, median {np.median(rms):.3f}, worst "
             f"{rms.max():.3f}. **The goal is not met**; the ablation says where it falls short and why:", ""]
    f1, f2 = (d["counts"]["ablation"].get(a) for a in abl[:2])
    lines += [f"- **FIS-1 earns its keep.** With FIS-1 alone (FIS-2 off) AFISMC is at or below ISMC in "
              f"{f1['wins_vs_baseline']} of {d['counts']['fair']} fair cells. FIS-1 is a switching function 1.70 × "
              "steeper than sat(s/φ) at s = 0, so inside the boundary layer it rejects model error and disturbance "
              "harder; where nothing but the nominal dynamics acts (no uncertainty, or a transient from rest) it "
              "ties with ISMC to within a fraction of a per cent.",
              f"- **FIS-2 does not.** FIS-2 alone is at or below ISMC in {f2['wins_vs_baseline']} of "
              f"{d['counts']['fair']} cells, and full AFISMC is at or below FIS-1-only AFISMC in "
              f"{f1['subject_beats']}. Why the schedule cannot help an ISM: with s(0) = 0 the error from a start at "
              "rest (or a step) follows the nominal loop e'' + Kp e' + Ki e = 0, whose ∫e² dt = ė(0)² / (2 Kp Ki). "
              "Tables 3.4/3.5 trade Kp against Ki: where |e| is large they raise Kp to PB and drop Ki to Z (or the "
              "reverse, in the other sign), so Kp·Ki falls to 0.75 of the base product (spread 0.5) and the "
              "transient gets longer, in every reading of the tables that keeps the base gains at e = ė = 0.",
              f"- The design was chosen on a development set, not on this matrix: `experiments/design_set.toml` "
              f"(other references, speeds, uncertainties and duration): there the default reading gives "
              f"{design['default']['counts']['wins']} of {design['default']['counts']['fair']} wins and "
              f"{design['default']['counts']['calm']} of {design['default']['counts']['fair']} calm cells, the "
              f"2019-literal one {design['2019-literal']['counts']['wins']} and "
              f"{design['2019-literal']['counts']['calm']}.", "",
              "![claims heat maps](claims_heatmaps.png)", "",
              "Every cell, every controller: [`reports/claims.md`](claims.md) (and `claims.json`).", ""]
    return lines


MECHANISM_CELL = {"name": "mechanism", "duration_s": 4.0, "start": "at_rest_on_reference",
                  "reference": {"kind": "circle", "center_m": [0.3, 0.1], "radius_m": 0.08, "period_s": 2.0},
                  "uncertainty": {"param_delta": 0.2, "input_gain_error": -0.2}}
MECHANISM_STEPS = [
    ("ISMC", "ismc", {}),
    ("AFISMC, 2019-literal reading", "afismc", READING_2019_LITERAL["afismc"]),
    ("  + integrated surface (eq. 3.52)", "afismc", READING_2019_LITERAL["afismc"] | {"sliding_surface": "integrated"}),
    ("  + gains filtered only", "afismc", READING_2019_LITERAL["afismc"] | {"gain_filter": "loop"}),
    ("  + FIS-2 reads \\|e\\| only", "afismc", READING_2019_LITERAL["afismc"] | {"fis2_sign": "magnitude"}),
    ("  FIS-2 inputs never saturate (scales x 20)", "afismc", READING_2019_LITERAL["afismc"]
     | {"e_scale_rad": [0.2], "de_scale_rad_s": [2.0]}),
    ("AFISMC, default reading", "afismc", READING_DEFAULT["afismc"]),
]


def _tv(x: np.ndarray, duration_s: float) -> float:
    return float(np.abs(np.diff(x, axis=0)).sum() / duration_s)


def mechanism_section() -> list[str]:
    """FIS-2's chattering isolated one mechanism at a time on one transient cell."""
    lines = ["## Why AFISMC chattered: the mechanism, measured", "",
             "One cell with a transient (circle r = 0.08 m, period 2 s, started at rest, +20 %, 4 s), one change at "
             "a time. Chattering is the total variation of τ per second (N·m/s), split into its nominal (eq. 3.51) "
             "and switching (eq. 3.55) parts; TV(Kp), TV(Ki) the scheduled gains' variation per second; "
             "'FIS-2 inputs clipped' the share of ticks at which |e| or |ė| is beyond the universe.", "",
             "| law | RMS (rad) | chattering | nominal part | switching part | TV(Kp) (1/s²) | TV(Ki) (1/s³) | FIS-2 inputs clipped |",
             "|---|---|---|---|---|---|---|---|"]
    for label, ctrl, params in MECHANISM_STEPS:
        r = run_case(case_from_dict({}, dict(MECHANISM_CELL, controller=ctrl, controller_params=params)))
        s, T = r.signals, r.case.duration_s
        c = r.case.controller_params
        e = np.abs(s["q_rad"] - s["q_des_rad"])
        de = np.abs(s["dq_rad_s"] - s["dq_des_rad_s"])
        clipped = (float(np.mean((e > np.asarray(c.e_scale_rad)) | (de > np.asarray(c.de_scale_rad_s))))
                   if ctrl == "afismc" else None)
        lines.append(f"| {label} | {_g(r.metrics['rms_rad'])} | {_g(r.metrics['chattering_nm_per_s'])} | "
                     f"{_g(_tv(s['ctrl_tau_nominal'], T))} | {_g(_tv(s['ctrl_tau_switching'], T))} | "
                     f"{_g(_tv(s['ctrl_kp'], T))} | {_g(_tv(s['ctrl_ki'], T))} | "
                     f"{'—' if clipped is None else f'{clipped:.0%}'} |")
    lines += ["", "The chattering is in the switching part, and the gains swing thousands of times their range per "
              "second: with eq. 3.53 the sliding variable s = ė + Kp e + Ki ∫e uses the gains of the current tick, "
              "so a change of Ki moves s by ΔKi·∫e at once (∫e is large after a transient); ṡ then holds "
              "dKp/dt·e + dKi/dt·∫e, which the switching part fights, which moves e and ė, which moves the gains "
              "again: a loop around FIS-2 whose gain is the schedule's slope times ∫e, far above the discrete "
              "stability limit. Clipped inputs are a symptom (the chattering drives ė beyond the universe), not "
              "the cause; widening FIS-2's input scales 20× stops the loop only by flattening the schedule until "
              "the gains barely move, which silences FIS-2 rather than fixing the law. The fix at the depth of the "
              "law: eq. 3.52 defines s through ż, the nominal closed loop integrated at each tick's gains, "
              "s = ė − ė(0) + ∫(Kp ė + Ki e) dt, for which ṡ = ë + Kp ė + Ki e holds for any gain schedule "
              "(eq. 3.53 is its closed form for constant gains). That alone takes the chattering from thousands to "
              "about ISMC's. The gain filter (first order with the nominal loop's time constant 1/√Ki_base = 50 ms: "
              "a schedule slower than the loop it schedules) takes the rest.", ""]
    lines += noise_table()
    return lines


NOISE_CELL = {"name": "noise", "duration_s": 4.0, "start": "on_reference",
              "reference": {"kind": "ramp", "q0_rad": [0.0, 0.3, -0.3], "rate_rad_s": [0.1, 0.1, 0.1]},
              "uncertainty": {"noise_q_rad": 1e-4, "noise_dq_rad_s": 5e-3}}


def noise_table() -> list[str]:
    """How the tables' sign asymmetry turns encoder noise into a bias (the |e| reading does not)."""
    base = run_case(case_from_dict({}, dict(NOISE_CELL, controller="ismc"))).metrics["rms_rad"]
    rows = []
    for label, params in (("(e, ė) in the project's sign, unfiltered", {"fis2_sign": "project", "gain_filter": "none"}),
                          ("(e, ė) in the project's sign, filtered", {"fis2_sign": "project"}),
                          ("(−e, −ė), the thesis's sign, unfiltered", {"fis2_sign": "thesis", "gain_filter": "none"}),
                          ("(\\|e\\|, sign(e) ė), unfiltered", {"gain_filter": "none"}),
                          ("(\\|e\\|, sign(e) ė), filtered: the default", {})):
        r = run_case(case_from_dict({}, dict(NOISE_CELL, controller="afismc", controller_params=params)))
        rows.append(f"| {label} | {_g(r.metrics['rms_rad'])} | {r.metrics['rms_rad'] / base:.2f} |")
    return ["Encoder noise (1e-4 rad, 5e-3 rad/s; slow ramp on the reference, no other uncertainty, integrated "
            f"surface): ISMC's RMS is {_g(base)} rad; AFISMC's, by what FIS-2 reads:", "",
            "| FIS-2 reads | RMS (rad) | / ISMC |", "|---|---|---|", *rows, "",
            "Read in either sign and unfiltered, the printed tables give Kp(e, ė) ≠ Kp(−e, −ė), so the product "
            "of a gain and zero-mean noise has a non-zero mean: a bias torque, and about five times the error "
            "noise alone makes. Either remedy removes it: the |e| reading makes the schedule even in the "
            "error's sign, and the filter averages the gains over the noise; the default reading has both "
            "(the |e| reading also makes the schedule the same for either direction of motion).", ""]


def stability_section() -> list[str]:
    """The switching loop's discrete loop product over every configuration of the planar arm."""
    g = np.linspace(-np.pi, np.pi, 181)
    q = np.stack(np.meshgrid(0 * g, g, g, indexing="ij"), -1).reshape(-1, 3)
    M = make_belief("planar3", "corrected").mass_matrix(q)
    inv = float(np.linalg.norm(np.linalg.inv(M), ord=2, axis=(-2, -1)).max())
    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, np.full(3, 50.0))
    rows = []
    for name in ("ismc", "afismc"):
        p = make_controller(name, {}, ctx).params_tuple
        prod = 0.001 * inv * float(p.gamma_nm.max()) * p.switch_slope / float(p.phi0_rad_s.min())
        rows.append(f"| {name.upper()} | {p.switch_slope:.2f} | {prod:.3f} |")
    return ["## The switching loop is stable on any reference", "",
            "Inside the boundary layer the switching loop is s_k+1 ≈ (1 − p) s_k with the loop product "
            "p = dt ‖M0⁻¹(q)‖ Γ u'(0) / φ; it is stable for p < 2 and keeps its sign (no tick-to-tick "
            "alternation) for p ≤ 1. Both laws now apply that rule at every tick from the belief's M0(q) "
            "(`phi_rule = \"discrete_stability\"`, `loop_gain_max = 1`): φ is raised where p would exceed 1. "
            f"On the planar arm the largest ‖M0⁻¹‖ over every configuration (q2, q3 on a 2° grid) is "
            f"{inv:.3f} kg⁻¹m⁻², so with the matrix's Γ = 20 N·m and φ = 0.25 rad/s:", "",
            "| law | u'(0) | largest loop product |", "|---|---|---|", *rows, "",
            "below 1 for every state, so on this arm the fixed φ = 0.25 suffices for any reference and the rule "
            "never binds in the matrix; it binds where gains are larger than the loop allows (the tuned PUMA "
            "comparison), and makes those loops monotone.", ""]


def _score(vals: dict) -> float:
    return max(abs(np.log2(vals[k] / THESIS_41[k])) for k in THESIS_41)


def table41_search(runs_dir: Path) -> tuple[list, list[str]]:
    """(setups sorted by score, axis names) from the search's table."""
    t = f"'{runs_dir}/table4_1_search/table/*.parquet'"
    axes = ["start", "belief", "amplitude", "frequency", "gains", "phi"]
    cols = ", ".join(f'"{a}"' for a in axes)
    q = (f"select {cols}, " + ", ".join(f"max(case when \"row\" = '{r}' then rms_rad end)" for r in THESIS_41)
         + f", max(saturation_fraction) from {t} group by all")
    setups = []
    for row in duckdb.sql(q).fetchall():
        vals = dict(zip(THESIS_41, row[len(axes):len(axes) + 4]))
        setups.append({"setup": dict(zip(axes, row[:len(axes)])), "rms": vals, "score": _score(vals),
                       "saturation": row[-1]})
    setups.sort(key=lambda s: s["score"])
    return setups, axes


def table41_section(runs_dir: Path, thesis_setup: dict) -> list[str]:
    setups, axes = table41_search(runs_dir)
    best = setups[0]
    lines = ["## Table 4.1 in magnitude: what setup would give the thesis's numbers?", "",
             f"`experiments/table4_1_search.toml` runs the four rows under {len(setups)} setups: start (on the "
             "reference, at rest), belief (corrected, as printed), reference amplitude and frequency (× 0.5, 1, 2 "
             "of Table 4.1's sine), gains (ω = 5, 10, 20 rad/s, Kp = 2ω, Ki = ω²) and φ (0.05, 0.25, 1 rad/s); "
             "Γ = 20 N·m, 10 s, the default reading. A setup's score is its worst row, max |log2(ours / thesis)|; "
             "within 2× on every row is a score ≤ 1.", "",
             "| rank | " + " | ".join(axes) + " | AFISM / thesis | AFISM+20% / thesis | ISM / thesis | ISM+20% / thesis | score |",
             "|---|" + "---|" * (len(axes) + 5)]
    for k, s in enumerate(setups[:8], 1):
        lines.append(f"| {k} | " + " | ".join(s["setup"][a] for a in axes) + " | "
                     + " | ".join(f"{s['rms'][r] / THESIS_41[r]:.2f}" for r in THESIS_41) + f" | {s['score']:.2f} |")
    lines += ["", f"**No setup is within 2× on all four rows**; the closest (rank 1) is {2 ** best['score']:.1f}× off on "
              "its worst row. It is committed as `experiments/table4_1_thesis_setup.toml`; run on its own it gives "
              + ", ".join(f"{r} {_g(thesis_setup[r])} rad ({thesis_setup[r] / THESIS_41[r]:.2f}×)" for r in THESIS_41)
              + ". What stands in the way is a ratio, not a scale: the thesis has AFISM 16 × below ISM without "
              "uncertainty (0.062) but only 2.2 × with it (0.446). Here the two laws share the nominal dynamics, so "
              "without model error they differ only by FIS-1's steeper switching and FIS-2's small gain changes; "
              f"over all {len(setups)} setups AFISM / ISM without uncertainty ranges from "
              f"{min(s['rms']['AFISM'] / s['rms']['ISM'] for s in setups):.3g} to "
              f"{max(s['rms']['AFISM'] / s['rms']['ISM'] for s in setups):.3g}, and the setups that bring it near "
              "0.062 put the +20 % rows far off.", "",
              "Sensitivity of the best setup: its score when one choice changes (the others kept):", "",
              "| choice | value | score |", "|---|---|---|"]
    for a in axes:
        for s in setups:
            if all(s["setup"][b] == best["setup"][b] for b in axes if b != a):
                mark = " (best)" if s is best else ""
                lines.append(f"| {a} | {s['setup'][a]}{mark} | {s['score']:.2f} |")
    return lines + [""]
