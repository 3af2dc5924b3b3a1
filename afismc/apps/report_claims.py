"""The report's sections on AFISMC's claim beyond the thesis's setup, each measured when written.

* the claims matrix (``experiments/claims.toml``) with the default reading and with the
  2019-literal one, its counts, the ablation and the heat maps;
* the cause of FIS-2's chattering, isolated one mechanism at a time on one transient cell;
* the switching loop's discrete stability over every configuration of the arm;
* Table 4.1 in magnitude: the search over the choices the thesis leaves unstated
  (``experiments/table4_1_search.toml``), its best setups and their sensitivity.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from afismc.controllers import Context, make_controller, phi_rule
from afismc.controllers.afismc import READING_2019_LITERAL, READING_BASELINE, READING_DEFAULT
from afismc.errors import ConfigError
from afismc.experiment import load_experiment
from afismc.robots import make_belief
from afismc.signals import DQ_DES_RAD_S, DQ_RAD_S, KI, KP, Q_DES_RAD, Q_RAD, TAU_NOMINAL, TAU_SWITCHING, ctrl
from afismc.sim.case import case_from_dict
from afismc.sim.simulate import run_case
from afismc.studies import claims as claims_mod
from afismc.studies import verdict
from afismc.studies.readings import THESIS_41
from afismc.studies.study import run_study


def _g(x, d=3):
    return "—" if x is None else f"{x:.{d}g}"


def run_claims(experiments_dir: Path, runs_dir: Path, name: str = "claims") -> dict:
    """The matrix under the default reading, the readings map's baseline (the previous default) and
    the 2019-literal reading: {reading: claims}."""
    exp = load_experiment(experiments_dir / f"{name}.toml")
    study, claims = exp.study, exp.claims
    if study is None or claims is None:
        raise ConfigError(f"{exp.path}: not a claims study (a [sweep] with a [claims] table)")
    out = {}
    for reading, plan in (("default", study),
                          ("baseline", study.with_controller_params(READING_BASELINE, f"{name}_baseline")),
                          ("2019-literal", study.with_controller_params(READING_2019_LITERAL,
                                                                        f"{name}_2019_literal"))):
        run_study(plan, runs_dir, fresh=True, description=exp.description)
        out[reading] = claims_mod.analyse(plan, claims, runs_dir / plan.experiment)
    return out


def _verdict_rows(res: dict, label: str) -> list[str]:
    rows = []
    for name, v in res["counts"]["verdict"].items():
        rows.append(f"| {label} | {name} | {v['n']} | {v['wins']} / {v['ties']} / {v['losses']} | "
                    f"{v['sign_test_p']:.2g} | {verdict.short(v).split(', ', 1)[1]} |")
    return rows


VERDICT_HEAD = ["| reading | comparison | fair cells | wins / ties / losses | sign test p | "
                "geo-mean RMS ratio [95 % interval] |", "|---|---|---|---|---|---|"]


def claims_section(res: dict, design: dict, runs_dir: Path, out_dir: Path) -> list[str]:
    d, base, lit = res["default"], res["baseline"], res["2019-literal"]
    cfg = d["config"]
    fair = [c for c in d["cells"] if c.get("fair")]
    rms = np.array([c["rms_ratio"] for c in fair])
    chat = np.array([c["chattering_ratio"] for c in fair])
    shutil.copy(runs_dir / "claims" / "claims.png", out_dir / "claims_heatmaps.png")
    shutil.copy(runs_dir / "claims" / "claims.md", out_dir / "claims.md")
    shutil.copy(runs_dir / "claims" / "claims.json", out_dir / "claims.json")
    c = d["counts"]
    v, m = c["verdict"]["AFISMC vs ISMC"], c["verdict"]["AFISMC vs ISMC slope-matched"]
    f1, f2 = c["verdict"]["AFISMC FIS-1 only vs ISMC"], c["verdict"]["AFISMC FIS-2 only vs ISMC"]
    share = c["at_or_below"] / max(c["fair"], 1)
    dv, dm = (design["default"]["counts"]["verdict"][k] for k in ("AFISMC vs ISMC", "AFISMC vs ISMC slope-matched"))
    lines = ["## AFISMC beyond the thesis's setup: the claims matrix (ideal plant)", "",
             "`experiments/claims.toml` (a sweep; `afismc run experiments/claims.toml`): 12 references (ramp, sine, "
             "step, quintic, straight line and circle through IK, each at two speeds), 2 starts (on the reference, "
             "at rest on it), 6 uncertainties (none, the thesis's +20 %, link 3 +50 %, a 1 Hz sine disturbance of "
             "1.5 N·m, encoder noise, joint friction), 4 s each, corrected belief, on the **ideal plant** (no loop "
             "delay, an ideal torque source, q̇ measured directly); ISMC, AFISMC, the **slope-matched ISMC** (φ = "
             "0.25 / 1.70 rad/s: sat(s/φ) as steep at s = 0 as AFISMC's FIS-1, an equal-effort baseline), ISMC "
             "and AFISMC **each tuned** once on the design set with one budget (the other equal-effort pair), AFISMC "
             "with FIS-1 only and with FIS-2 only, SMC and CTC. One parameter set for all (Table 4.1's base gains), "
             f"nothing tuned per cell. A cell is fair when neither law of a comparison saturates more than "
             f"{cfg['max_saturation']:.0%} of the time; a reference that starts at rest (step, quintic, line) gives "
             "the same run from either start, counted once. It was run once per reading, after the rule had "
             "chosen the default on the design set (previous section). Every verdict: wins / ties / losses (a tie "
             f"within {cfg['tie_band']:.0%}, or both RMS errors below {cfg['resolution_floor_rad']:g} rad), the "
             "sign test of wins against losses, and the geometric-mean RMS ratio (below 1: the first law lower) "
             "with a 95 % bootstrap interval resampling the 12 references whole.", "",
             *VERDICT_HEAD, *_verdict_rows(lit, "2019-literal"),
             *_verdict_rows(base, "baseline (the previous default)"),
             *_verdict_rows(d, "**default** (the rule's pick)"), "",
             f"**Against the ISMC of the thesis's gains** AFISMC wins {v['wins']}, ties {v['ties']} and loses "
             f"{v['losses']} of {v['n']} fair cells (ratio {v['geomean_ratio']:.3f}, interval [{v['ci'][0]:.3f}, "
             f"{v['ci'][1]:.3f}]). **Against the slope-matched ISMC it wins {m['wins']}, ties {m['ties']} and loses "
             f"{m['losses']}** (ratio {m['geomean_ratio']:.3f}, [{m['ci'][0]:.3f}, {m['ci'][1]:.3f}]): "
             + ("the claim does not survive an equal-effort baseline; AFISMC's lead over ISMC is the switching "
                "function's slope at s = 0, which an ISMC gets by a smaller φ."
                if m["ci"][0] > 1.0 else "the claim survives an equal-effort baseline."
                if m["ci"][1] < 1.0 else "an equal-effort baseline and AFISMC are not separated."),
             f"**Tuned alike** (each law tuned once on the design set with one Optuna budget, "
             "`experiments/tuned_baselines.toml`), AFISMC tuned against ISMC tuned: "
             f"{verdict.short(c['verdict']['AFISMC tuned vs ISMC tuned'])} "
             f"({call(c['verdict']['AFISMC tuned vs ISMC tuned'])}); the thesis-gain AFISMC against ISMC tuned: "
             f"{verdict.short(c['verdict']['AFISMC vs ISMC tuned'])} (wins / ties / losses, ratio [interval]).",
             f"Counted the old way (RMS at or below ISMC's, ties included) it is {c['at_or_below']} of {c['fair']} "
             f"({share:.0%}; the goal: 90 %, " + ("**met**" if share >= 0.9 else "**not met**") + "). AFISMC's "
             f"chattering stays within {chat.max():.2f} × ISMC's in {c['calm']} of {c['fair']} fair cells (the goal: "
             f"1.5 × in all; on this ideal plant: the realism section says what a delay does). The RMS ratio AFISMC "
             f"/ ISMC: median {np.median(rms):.3f}, worst {rms.max():.3f}.", "",
             f"- **FIS-1** (FIS-2 off) against ISMC: {f1['wins']} / {f1['ties']} / {f1['losses']}, ratio "
             f"{f1['geomean_ratio']:.3f} [{f1['ci'][0]:.3f}, {f1['ci'][1]:.3f}]: a switching function 1.70 × steeper "
             "than sat(s/φ) at s = 0 rejects model error and disturbance harder inside the boundary layer; where "
             "nothing but the nominal dynamics acts it ties with ISMC.",
             f"- **FIS-2** (FIS-1 off) against ISMC: {f2['wins']} / {f2['ties']} / {f2['losses']}, ratio "
             f"{f2['geomean_ratio']:.3f} [{f2['ci'][0]:.3f}, {f2['ci'][1]:.3f}] under the default reading. The "
             "previous report explained the baseline's losses by ∫e² dt = ė(0)² / (2 Kp Ki) for the nominal loop "
             "e'' + Kp e' + Ki e = 0 and said the schedule lengthens transients *in every reading*: that was wrong. "
             "The formula holds only for e(0) = 0; a step of height h from rest gives ∫e² dt = (h²/2)(Kp/Ki + "
             "1/Kp), which a schedule that starts with Kp low and Ki high (Tables 3.4/3.5 at large e) shortens, and "
             "which reading of FIS-2's inputs puts the errors in that part of the tables decides the sign of the "
             "effect (the readings map).",
             f"- The default was chosen on the design set only (`experiments/design_set.toml`: other references, "
             f"speeds, uncertainties and duration; a validation split, not a held-out test: it shares the arm, the "
             f"gains, the starts and the kinds of reference with the matrix). There, against ISMC: "
             f"{verdict.short(dv)}; against the slope-matched ISMC: {verdict.short(dm)} (wins / ties / losses, "
             f"ratio [interval]). The baseline reading there is at or below ISMC in "
             f"{design['baseline']['counts']['at_or_below']} of {design['baseline']['counts']['fair']}, the "
             f"2019-literal in {design['2019-literal']['counts']['at_or_below']} and calm in "
             f"{design['2019-literal']['counts']['calm']}.", "",
             "![claims heat maps](claims_heatmaps.png)", "",
             "Every cell, every controller: [`reports/claims.md`](claims.md) (and `claims.json`).", ""]
    return lines


HELDOUT = (("heldout", "planar arm: chirps, figure eights, lighter plant, square disturbance, link 2 +60 %"),
           ("heldout_puma560", "PUMA 560, wrist welded: sine, chirp, quintic; none, +20 %, lighter −20 %"),
           ("heldout_ur5e", "UR5e, six joints: sine, chirp, quintic; none, +20 %, lighter −20 %"))


def run_heldout(experiments_dir: Path, runs_dir: Path) -> dict:
    """The held-out studies (committed before anything ran on them), each run and read:
    {name: claims}."""
    out = {}
    for name, _ in HELDOUT:
        exp = load_experiment(experiments_dir / f"{name}.toml")
        if exp.study is None or exp.claims is None:
            raise ConfigError(f"{exp.path}: not a claims study (a [sweep] with a [claims] table)")
        run_study(exp.study, runs_dir, fresh=True, description=exp.description)
        out[name] = claims_mod.analyse(exp.study, exp.claims, runs_dir / exp.study.experiment)
    return out


def heldout_section(res: dict) -> list[str]:
    """The out-of-distribution verdict: AFISMC against each baseline on each held-out study."""
    lines = ["## The held-out set: the out-of-distribution verdict (ideal plant)", "",
             "`experiments/heldout.toml`, `heldout_puma560.toml` and `heldout_ur5e.toml` were committed, with the "
             "verdict they are read by, before anything ran on them, and were run once: reference families, arms, "
             "a plant lighter than believed (which raises the switching loop's product p) and disturbances that "
             "neither the design set nor the claims matrix has, under the claims matrix's gains and the default "
             "reading. AFISMC's claim holds out of distribution against a baseline when the ratio's interval lies "
             "below 1. On the arms the interval resamples only 3 references: read it as rough. The tuned pair "
             "(each law tuned once on the design set) was added to the three files after their first run and run "
             "once; the other levels' runs are the first run's bit for bit.", "",
             "| held-out study | what | comparison | fair cells | wins / ties / losses | sign test p | "
             "geo-mean RMS ratio [95 % interval] | call |", "|---|---|---|---|---|---|---|---|"]
    for name, what in HELDOUT:
        for v in res[name]["counts"]["verdict"].values():
            lines.append(f"| `{name}` | {what} | {v['subject']} vs {v['baseline']} | {v['n']} | "
                         f"{v['wins']} / {v['ties']} / {v['losses']} | {v['sign_test_p']:.2g} | "
                         f"{verdict.short(v).split(', ', 1)[1]} | "
                         f"{_call(v)} |")
    return lines + [""]


REALISM_IDEAL = {"delay": "0 ms", "lag": "0 ms", "sensing": "exact"}


def call(v: dict) -> str:
    """A plant's call from AFISMC's verdict against a baseline: ``better`` when the ratio's interval
    lies below 1, ``worse`` above 1, else ``not separated`` (``—`` without an interval)."""
    if v["ci"] is None:
        return "—"
    return "better" if v["ci"][1] < 1.0 else "worse" if v["ci"][0] > 1.0 else "not separated"


def _call(v: dict) -> str:
    c = call(v)
    return f"**{c}**" if c in ("better", "worse") else c


def run_realism(experiments_dir: Path, runs_dir: Path) -> tuple[dict, list[dict]]:
    """The realism study (``experiments/realism.toml``) run (or resumed) and split by plant."""
    exp = load_experiment(experiments_dir / "realism.toml")
    if exp.study is None or exp.claims is None:
        raise ConfigError(f"{exp.path}: not a claims study (a [sweep] with a [claims] table)")
    run_study(exp.study, runs_dir, fresh=True, description=exp.description)
    res = claims_mod.analyse(exp.study, exp.claims, runs_dir / exp.study.experiment)
    return res, claims_mod.verdict_map(res, exp.claims, tuple(REALISM_IDEAL), REALISM_IDEAL)


def realism_section(res: dict, rows: list[dict], out_dir: Path) -> list[str]:
    """The second map: the verdicts per plant (delay x lag x sensing), absolute chattering beside."""
    bases = list(rows[0]["verdict"])                 # "ISMC", ..., and "AFISMC tuned vs ISMC tuned"
    laws = list(rows[0]["median_chattering_nm_per_s"])
    realism_figure(rows, bases, out_dir / "realism_map.png")
    calls = {b: [_call(r["verdict"][b]) for r in rows] for b in bases}
    calm = {law: sum(r["calm"][law] is True for r in rows) for law in laws}
    lines = ["## The verdicts on a plant with a real loop: delay, motor lag, quantized sensing", "",
             "`experiments/realism.toml`, committed with its verdict criteria before its first run: ISMC, AFISMC "
             "and the slope-matched ISMC (and, added after the first run, ISMC and AFISMC each tuned on the design "
             "set) on the claims matrix's 12 references, both starts, under +20 % (links "
             "+20 %, motors −20 %), 4 s, over transport delay {0, 1, 2, 3 ms} × first-order motor lag {0, 5, 10, "
             "20 ms} × sensing {exact; a 16-bit encoder with q̇ by backward difference; the same with q̇ filtered at "
             "200 Hz} (48 plants, `afismc/sim/realism.py`). The controllers believe none of it (believed delay 0). "
             "Per plant: AFISMC's verdict against each baseline (as in the claims matrix) and its call: **better** "
             "when the ratio's interval lies below 1, **worse** above 1, else not separated; a law *chatters* in a "
             "cell when its chattering exceeds 10 × its own on the ideal plant in that cell.", ""]
    for b in bases:
        lines.append(f"- {pair_label(b)}: better on {calls[b].count('**better**')} of {len(rows)} plants, worse "
                     f"on {calls[b].count('**worse**')}, not separated on {calls[b].count('not separated')}, no "
                     f"verdict on {calls[b].count('—')} (fair cells on fewer than two references).")
    unfair = unfair_cells(res, laws)
    lines.append("- Unfair cells (a motor at its limit more than 5 % of the time, or diverged) on the plants with "
                 "a delay or a lag: " + ", ".join(f"{law} {n} of {m}" for law, (n, m) in unfair.items()) + ".")
    lines += [f"- Calm (chatters in no fair cell): {', '.join(f'{law} on {calm[law]}' for law in laws)} of "
              f"{len(rows)} plants.", "",
              "![realism map](realism_map.png)", "",
              "| delay | lag | sensing | "
              + " | ".join(f"{pair_label(b)}: W / T / L, ratio [interval] | call" for b in bases)
              + " | median chattering (N·m/s) " + " / ".join(laws) + " | cells chattering " + " / ".join(laws) + " |",
              "|---|---|---|" + "---|---|" * len(bases) + "---|---|"]
    for r in rows:
        lv = r["levels"]
        lines.append(f"| {lv['delay']} | {lv['lag']} | {lv['sensing']} | "
                     + " | ".join(f"{verdict.short(r['verdict'][b])} | {_call(r['verdict'][b])}" for b in bases)
                     + " | " + " / ".join(_g(r["median_chattering_nm_per_s"][law]) for law in laws)
                     + " | " + " / ".join(str(r["chatters"][law]) for law in laws) + " |")
    return lines + [""]


def unfair_cells(res: dict, laws: list[str]) -> dict[str, tuple[int, int]]:
    """Per law, (cells saturated above 5 % or diverged, cells) on the plants with a delay or a lag."""
    out = {}
    real = [c for c in res["cells"] if not c["duplicate_of"]
            and (c["levels"]["delay"], c["levels"]["lag"]) != (REALISM_IDEAL["delay"], REALISM_IDEAL["lag"])]
    for law in laws:
        ms = [c["by_controller"].get(law) for c in real]
        bad = sum(m is not None and (not m["ok"] or (m["saturation_fraction"] or 0.0) > res["config"]["max_saturation"])
                  for m in ms)
        out[law] = (bad, sum(m is not None for m in ms))
    return out


def pair_label(key: str) -> str:
    """A verdict_map key in words: a baseline's name is AFISMC against it; "A vs B" is itself."""
    return key if " vs " in key else f"AFISMC vs {key}"


def realism_figure(rows: list[dict], bases: list[str], path: Path) -> Path:
    """log2 of AFISMC's geometric-mean RMS ratio against each baseline, per plant (rows: delay x
    lag, columns: sensing), the call written in each square; and each law's median chattering."""
    import matplotlib

    from afismc.plots import save_png, subplots

    keys = sorted({(r["levels"]["delay"], r["levels"]["lag"]) for r in rows},
                  key=lambda k: [float(x.split()[0]) for x in k])
    cols = list(dict.fromkeys(r["levels"]["sensing"] for r in rows))
    fig, panels = subplots(1, len(bases) + 1, figsize=(6 * (len(bases) + 1), 0.35 * len(keys) + 2.5))
    for ax, b in zip(panels, bases):
        grid = np.full((len(keys), len(cols)), np.nan)
        for r in rows:
            i, j = keys.index((r["levels"]["delay"], r["levels"]["lag"])), cols.index(r["levels"]["sensing"])
            g = r["verdict"][b]["geomean_ratio"]
            grid[i, j] = np.log2(g) if g else np.nan
            ax.text(j, i, {"**better**": "better", "**worse**": "worse"}.get(_call(r["verdict"][b]), ""),
                    ha="center", va="center", fontsize=7)
        lim = max(0.5, float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 0.5)
        im = ax.imshow(grid, cmap=matplotlib.colormaps["RdBu_r"], vmin=-lim, vmax=lim, aspect="auto")
        ax.set_title(f"log2 geo-mean RMS, {pair_label(b)} (blue: the first lower)", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.6)
    ax = panels[-1]
    laws = list(rows[0]["median_chattering_nm_per_s"])
    grid = np.array([[np.log10(max(next(r for r in rows if (r["levels"]["delay"], r["levels"]["lag"]) == k
                                        and r["levels"]["sensing"] == c)["median_chattering_nm_per_s"][law] or 1.0,
                                   1.0)) for c in cols for law in laws] for k in keys])
    im = ax.imshow(grid, cmap="viridis", aspect="auto")
    ax.set_title("log10 median chattering (N·m/s), per sensing: " + " | ".join(laws), fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.6)
    ax.set_xticks(range(len(cols) * len(laws)), [f"{c[:10]}: {law}" for c in cols for law in laws],
                  rotation=60, ha="right", fontsize=6)
    for a in panels[:-1]:
        a.set_xticks(range(len(cols)), cols, rotation=20, ha="right", fontsize=8)
    for a in panels:
        a.set_yticks(range(len(keys)), [f"delay {d}, lag {g}" for d, g in keys], fontsize=7)
    fig.tight_layout()
    return save_png(fig, path, 90)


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
             "| law | RMS (rad) | chattering | nominal part | switching part | TV(Kp) (1/s²) | TV(Ki) (1/s³) | "
             "FIS-2 inputs clipped |",
             "|---|---|---|---|---|---|---|---|"]
    for label, law, params in MECHANISM_STEPS:
        r = run_case(case_from_dict({}, dict(MECHANISM_CELL, controller=law, controller_params=params)))
        s, T = r.signals, r.case.duration_s
        c: Any = r.case.controller_params        # AFISMC's or ISMC's Config
        e = np.abs(s[Q_RAD] - s[Q_DES_RAD])
        de = np.abs(s[DQ_RAD_S] - s[DQ_DES_RAD_S])
        clipped = (float(np.mean((e > np.asarray(c.e_scale_rad)) | (de > np.asarray(c.de_scale_rad_s))))
                   if law == "afismc" else None)
        lines.append(f"| {label} | {_g(r.metrics['rms_rad'])} | {_g(r.metrics['chattering_nm_per_s'])} | "
                     f"{_g(_tv(s[ctrl(TAU_NOMINAL)], T))} | {_g(_tv(s[ctrl(TAU_SWITCHING)], T))} | "
                     f"{_g(_tv(s[ctrl(KP)], T))} | {_g(_tv(s[ctrl(KI)], T))} | "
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
    """How the tables' sign asymmetry turns encoder noise into a bias, at the baseline's input scales
    (0.01 rad, 0.1 rad/s, where the noise spans the tables), and what the default reading does."""
    base = run_case(case_from_dict({}, dict(NOISE_CELL, controller="ismc"))).metrics["rms_rad"]
    narrow = {"e_scale_rad": [0.01], "de_scale_rad_s": [0.1]}
    raw = narrow | {"gain_filter": "none"}
    rows, ratio = [], {}
    for key, label, params in (
            ("project", "(e, ė) in the project's sign, unfiltered", raw | {"fis2_sign": "project"}),
            ("project filtered", "(e, ė) in the project's sign, filtered", narrow | {"fis2_sign": "project"}),
            ("thesis", "(−e, −ė), the thesis's sign, unfiltered", raw | {"fis2_sign": "thesis"}),
            ("magnitude", "(\\|e\\|, sign(e) ė), unfiltered", raw | {"fis2_sign": "magnitude"}),
            ("baseline", "(\\|e\\|, sign(e) ė), filtered: the baseline", narrow | {"fis2_sign": "magnitude"}),
            ("default", "the default reading: (e, ė) at 0.1 rad, 1 rad/s, filtered", {})):
        r = run_case(case_from_dict({}, dict(NOISE_CELL, controller="afismc", controller_params=params)))
        ratio[key] = r.metrics["rms_rad"] / base
        rows.append(f"| {label} | {_g(r.metrics['rms_rad'])} | {ratio[key]:.2f} |")
    return ["Encoder noise (1e-4 rad, 5e-3 rad/s; slow ramp on the reference, no other uncertainty, integrated "
            f"surface): ISMC's RMS is {_g(base)} rad; AFISMC's, by what FIS-2 reads (the first five at the "
            "baseline's input scales, 0.01 rad and 0.1 rad/s, which the noise spans):", "",
            "| FIS-2 reads | RMS (rad) | / ISMC |", "|---|---|---|", *rows, "",
            "Read in either sign and unfiltered, the printed tables give Kp(e, ė) ≠ Kp(−e, −ė), so the product "
            "of a gain and zero-mean noise has a non-zero mean: a bias torque, "
            f"{ratio['project']:.1f} × (project sign) and {ratio['thesis']:.1f} × (thesis sign) ISMC's error. "
            f"The |e| reading alone leaves {ratio['magnitude']:.2f} ×, the filter alone "
            f"{ratio['project filtered']:.2f} ×. "
            f"The default reading, with its wider input scales (the noise stays near the tables' centre) and the "
            f"filter, gives {ratio['default']:.2f} ×.", ""]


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
    limits = ", ".join(f"{phi_rule.delay_limit(d):.3f} at d = {d}" for d in (1, 2, 3))
    return ["## The switching loop without delay is stable on any reference; with delay it is not", "",
            "Inside the boundary layer the switching loop is s_k+1 ≈ (1 − p) s_k with the loop product "
            "p = dt ‖M0⁻¹(q)‖ Γ u'(0) / φ; it is stable for p < 2 and keeps its sign (no tick-to-tick "
            "alternation) for p ≤ 1. Both laws apply that rule at every tick from the belief's M0(q) "
            "(`phi_rule = \"discrete_stability\"`, `loop_gain_max = 1`): φ is raised where p would exceed 1. "
            f"On the planar arm the largest ‖M0⁻¹‖ over every configuration (q2, q3 on a 2° grid) is "
            f"{inv:.3f} kg⁻¹m⁻², so with the matrix's Γ = 20 N·m and φ = 0.25 rad/s:", "",
            "| law | u'(0) | largest loop product |", "|---|---|---|", *rows, "",
            "below 1 for every state, so on this arm, **with no loop delay**, the fixed φ = 0.25 suffices for any "
            "reference and the rule never binds in the matrix. That holds only for a loop that measures, "
            "computes and applies in one tick: with d ticks of transport delay the loop is "
            "s_k+1 = s_k − p s_k−d, stable only for p < 2 sin(π / (2(2d + 1))) "
            f"({limits}; `afismc.controllers.phi_rule`, checked against the roots of its characteristic "
            "polynomial). AFISMC's steeper FIS-1 puts its product above the d = 2 limit where ISMC's stays "
            "below it: with 2 ms of delay (`actuator.delay_s`) AFISMC limit-cycles on a fast circle from rest "
            "while ISMC does not, and at 3 ms both do (`tests/test_realism.py`). Declaring the delay to the "
            "controllers (`controller_params.believed_delay_s`) shrinks the rule's product to that limit "
            "and calms both.", ""]


def table41_section(search: dict, thesis_setup: dict) -> list[str]:
    """Table 4.1 in magnitude: the search (a readings study on the four rows), its best setups, the
    best one's sensitivity, and the committed best setup run on its own (``thesis_setup``: row name
    -> RunResult) with every row's chattering."""
    from afismc.studies.readings import AXIS

    grid = list(search["config"]["grid"])
    base = search["config"]["base"] or {}
    setups = [r for r in search["readings"] if r["table4_1"]["score"] is not None
              and set(r["choice"]) - set(base) <= set(grid) and all(r["choice"].get(a) == k for a, k in base.items())]
    setups.sort(key=lambda r: r["table4_1"]["score"])
    best = setups[0]
    within = [r for r in setups if r["table4_1"]["score"] <= 1.0]

    def level(r, a):
        return r["choice"].get(a, AXIS[a].levels[0].key)
    lines = ["## Table 4.1 in magnitude: what setup would give the thesis's numbers?", "",
             "`experiments/table4_1_search.toml` (a readings study on Table 4.1's rows only) runs the four rows "
             "under every combination of " + ", ".join(f"`{a}` ({len(AXIS[a].levels)})"
                                                                           for a in grid)
             + " (levels: `afismc list --readings`), the rest as in `experiments/table4_1.toml` (Table 4.1's sine, "
             "10 s, the default reading, φ = 0.25 rad/s). A setup's score is its worst row, max |log2(ours / "
             "thesis)|; within 2× on every row is a score ≤ 1.", "",
             f"**{len(within)} of the {len(setups)} setups in which all four rows ran are within 2× on all four "
             "rows**"
             + (f"; the best is {2 ** best['table4_1']['score']:.2f}× off on its worst row." if setups else "."), "",
             "| rank | " + " | ".join(grid) + " | AFISM / thesis | AFISM+20% / thesis | ISM / thesis | "
             "ISM+20% / thesis | score |", "|---|" + "---|" * (len(grid) + 5)]
    for k, r in enumerate(setups[:10], 1):
        t = r["table4_1"]["rms_rad"]
        lines.append(f"| {k} | " + " | ".join(level(r, a) for a in grid) + " | "
                     + " | ".join(f"{t[row] / THESIS_41[row]:.2f}" for row in THESIS_41)
                     + f" | {r['table4_1']['score']:.2f} |")
    ratio = [r["table4_1"]["rms_rad"]["AFISM"] / r["table4_1"]["rms_rad"]["ISM"] for r in setups]
    lines += ["", f"The previous report said two laws that share their nominal dynamics cannot give AFISM 16× below "
              f"ISM (the thesis's 0.062) as well as the +20 % rows: over these setups AFISM / ISM without "
              f"uncertainty ranges from {min(ratio):.2g} to {max(ratio):.3g}, so that sentence was false; what it "
              "takes is read off the best setups above.", "",
              "Sensitivity of the best setup: its score when one choice changes (the others kept):", "",
              "| choice | value | score |", "|---|---|---|"]
    for a in grid:
        for r in setups:
            if all(level(r, b) == level(best, b) for b in grid if b != a):
                lines.append(f"| {a} | {level(r, a)}{' (best)' if r is best else ''} | {r['table4_1']['score']:.2f} |")
    if thesis_setup:
        lines += ["", "The best setup is committed as `experiments/table4_1_thesis_setup.toml` "
                  "(`make experiment NAME=table4_1_thesis_setup`); run on its own:", "",
                  "| row | ours (rad) | thesis (rad) | ours / thesis | chattering (N·m/s) | saturation |",
                  "|---|---|---|---|---|---|"]
        for row, res in thesis_setup.items():
            m = res.metrics
            lines.append(f"| {row} | {_g(m['rms_rad'])} | {THESIS_41[row]:g} | {m['rms_rad'] / THESIS_41[row]:.2f} | "
                         f"{_g(m['chattering_nm_per_s'])} | {m['saturation_fraction']:.3f} |")
        lines += ["", "Where this setup departs from or contradicts the thesis's own text:", ""]
        lines += [f"- {n}" for n in _setup_notes(best, grid, thesis_setup)]
    return lines + [""]


def _setup_notes(best: dict, grid: list[str], runs: dict) -> list[str]:
    """Plain sentences on what the best Table 4.1 setup assumes that the thesis does not say, or denies."""
    from afismc.studies.readings import AXIS

    c = best["choice"]
    chat = {row: r.metrics["chattering_nm_per_s"] for row, r in runs.items()}
    notes = []
    if c.get("ism_switching") == "sign":
        notes.append(f"ISM switches by sign(s), as eq. 3.55 prints it, and chatters at {_g(chat['ISM'])} N·m/s "
                     f"(+20 %: {_g(chat['ISM+20%'])}; AFISM {_g(chat['AFISM'])}), where the thesis calls ISMC "
                     "\"chattering free\" (§1.1.1, §1.1.2): this setup contradicts that claim.")
    if c.get("control_period", "1ms") != "1ms":
        notes.append(f"The controllers run every {c['control_period'].replace('ms', ' ms')} with the physics at 1 ms: "
                     "the thesis states no sample time (Ch. 4 names only Simulink), so this is a choice, not a "
                     "finding.")
    if c.get("plus_20") in ("a11", "a11+motor"):
        notes.append("\"+20 %\" is read as Fig. 4.11's caption (a11 + 20 %, as joint-1 rotor inertia"
                     + (", motors delivering 20 % less" if c["plus_20"] == "a11+motor" else "")
                     + "), not every link's mass and inertia.")
    for a in ("start", "belief", "t41_amplitude", "base_gains", "gamma"):
        if a in c and a in grid:
            notes.append(f"{AXIS[a].question[0].upper() + AXIS[a].question[1:]}: {AXIS[a].level(c[a]).meaning} "
                         "(the thesis gives none).")
    notes.append(f"{len(grid)} free choices were searched to fit four numbers: a setup that matches is a possible "
                 "reading of the thesis, not evidence of the setup it used.")
    return notes


def run_readings(experiments_dir: Path, runs_dir: Path, name: str = "readings") -> dict:
    """The readings map (a study), analysed.  A finished table of the same plan is reused (a study
    resumes only into a table whose fingerprint matches, and its rows are the same bit for bit)."""
    from afismc.studies.readings import analyse as analyse_readings

    exp = load_experiment(experiments_dir / f"{name}.toml")
    if exp.study is None or exp.readings is None:
        raise ConfigError(f"{exp.path}: not a readings study (a [sweep] with a [readings] table)")
    summary = run_study(exp.study, runs_dir, description=exp.description)
    res = analyse_readings(exp.study, exp.readings, runs_dir / exp.name)       # (written there too)
    st = summary["study"]
    res["runs"] = st["runs"]
    return res


def _fig(x, d=3):
    return "never" if x is None else f"{x:.{d}g}"


def _design_by_reading(res: dict, rs: dict, pick: dict) -> list[str]:
    """The design set's verdict under the best readings, the baseline and the 2019-literal one."""
    lines = ["### AFISMC against ISMC on the design set, by reading", "",
             "| reading | at or below / fair | wins / ties / losses | sign test p | calm | geo-mean RMS ratio "
             "[95 % interval] | worst ratio |", "|---|---|---|---|---|---|---|"]
    top = sorted(res["readings"], key=lambda r: (-r["design"]["wins"], r["reading"]))
    for r in top[:8] + [rs["baseline"], rs["2019-literal"]]:
        d, v = r["design"], r["design"]["verdict"]
        lines.append(f"| `{r['reading']}`{' (default)' if r is pick else ''} | {d['wins']} / {d['fair']} | "
                     f"{v['wins']} / {v['ties']} / {v['losses']} | {v['sign_test_p']:.2g} | {d['calm']} | "
                     f"{verdict.short(v).split(', ', 1)[1]} | {_g(d['worst_rms_ratio'])} |")
    return lines


def _rule_pick(ch: dict, pick: dict, rs: dict) -> str:
    """The paragraph on the readings rule's pick (or that it kept none), its order, how it counts
    ties, and the default's verdict against ISMC on the design set."""
    return (
        (f"**The rule's pick, now the default:** `{ch['reading']}` ({ch['kept']} of {ch['candidates']} "
         "candidates passed its clauses)" if ch["reading"] is not None else
         f"**The rule kept none of its {ch['candidates']} candidates**: the baseline stays the default")
        + f": on the design set AFISMC is at or below ISMC in {pick['design']['wins']} of "
        f"{pick['design']['fair']} fair cells, calm in {pick['design']['calm']}, geometric-mean RMS ratio "
        f"{_g(pick['design']['geomean_rms_ratio'])}; the baseline {rs['baseline']['design']['wins']} of "
        f"{rs['baseline']['design']['fair']}. "
        + ((("Next in the rule's order: " + (", ".join(f"`{r}`" for r in ch["runner_up"]) or "none") + ". ")
            if ch["reading"] is not None else "")     # (a choice that kept none has no order)
           + "The rule counts ties as wins (it was committed so)"
           + (f"; counting only wins beyond the {verdict.TIE_BAND:.0%} tie band and the "
              f"{verdict.RESOLUTION_FLOOR_RAD:g} rad floor, the same clauses would pick "
              f"`{ch.get('by_strict_wins')}`"
              + (" too." if ch.get("by_strict_wins") == ch["reading"] else
                 ": the default is not robust to how a tie is counted.")
              if ch["reading"] is not None else ".")) + " Against ISMC on the design set the "
        f"default's verdict is {verdict.sentence(pick['design']['verdict'], 'AFISMC', 'ISMC', groups='cells')}"
        " (the map's works carry no reference group, so its interval resamples cells: narrower than one "
        "over references would be).")


def readings_section(res: dict, runs_dir: Path, out_dir: Path) -> list[str]:
    """The open choices, the rule, its pick, the map and each claim's verdict by reading."""
    from afismc.studies.readings import AXES, RULE, axes_table

    shutil.copy(runs_dir / "readings" / "readings.png", out_dir / "readings_map.png")
    shutil.copy(runs_dir / "readings" / "readings.json", out_dir / "readings.json")
    rs = {r["reading"]: r for r in res["readings"]}
    ch = res["choice"]
    pick = rs[ch["reading"]] if ch["reading"] is not None else rs["baseline"]    # none kept: the baseline stays
    lines = ["", "## What the thesis leaves open: the claims as a map over readings", "",
             "Every choice the thesis leaves unstated is an axis of named levels, each level with the passage that "
             "allows it (`afismc list --readings`; `afismc/studies/readings.py`). The first level of each axis is the "
             "*baseline*, the reading the project shipped before this map (for the shared and setup axes: what each "
             "experiment file says); * marks a level no printed passage supports.", "",
             "| axis | scope | level | meaning | passage |", "|---|---|---|---|---|"]
    last = None
    for row in axes_table():
        first = row["axis"] != last
        last = row["axis"]
        cell = {k: str(v).replace("|", "\\|") for k, v in row.items()}     # a | in the text is not a column
        lines.append(f"| {cell['axis'] if first else ''} | {cell['scope'] if first else ''} | "
                     f"{cell['level']}{' *' if row['departs'] else ''}{' (baseline)' if row['baseline'] else ''}"
                     f"{' (default)' if row['default'] else ''} | {cell['meaning']} | {cell['passage']} |")
    n_axes = len(AXES)
    lines += ["", f"`experiments/readings.toml` (`make experiment NAME=readings`, {res['runs']} runs, "
              f"its time in `runs/readings/summary.json`) runs {len(res['readings'])} readings of these {n_axes} axes "
              "(the baseline, the grid of FIS-2's scales × sign × targets × the gain filter, every other level of "
              "every axis alone, and the 2019-literal reading), each with ISMC and AFISMC on the design set's "
              "cells, Table 4.1's rows and Fig. 4.24's steps (0.05 and 0.1 rad, on all joints at once and on each "
              "joint alone).", "",
              "**The rule**, written into `experiments/readings.toml` (and the docs' Readings page) before the "
              f"study was first run: {RULE}", "",
              _rule_pick(ch, pick, rs), "",
              "![the readings map](readings_map.png)", "",
              "The map: one row per reading (► the default), its design-set win and calm shares, the log2 of its "
              "geometric-mean RMS ratio, its Table 4.1 score (worst |log2(ours / thesis)| over the four rows) and "
              "where Fig. 4.24's claim holds. Every figure: [`reports/readings.json`](readings.json).", ""]
    lines += _design_by_reading(res, rs, pick)
    steps = list(pick["fig4_24"])
    hold_all = [r["reading"] for r in res["readings"] if r["fig4_24"] and all(r["fig4_24_holds"].values())]
    lines += ["", "### Fig. 4.24 by reading", "",
              "The claim: AFISMC's rise time (10–90 %) and settling time (2 %) are lower than ISMC's and its "
              "undershoot is not higher, on every joint that steps. Under the default reading:", "",
              "| step | joint | rise AFISMC / ISMC (s) | settling AFISMC / ISMC (s) | undershoot AFISMC / ISMC (%) | "
              "overshoot AFISMC / ISMC (%) | holds |", "|---|---|---|---|---|---|---|"]
    for w in steps:
        for j, f in pick["fig4_24"][w]["joints"].items():
            a, i = f["afismc"], f["ismc"]
            lines.append(f"| {w} | {j} | {_fig(a['rise_time_s'])} / {_fig(i['rise_time_s'])} | "
                         f"{_fig(a['settling_time_s'])} / {_fig(i['settling_time_s'])} | "
                         f"{_fig(a['undershoot_pct'])} / {_fig(i['undershoot_pct'])} | "
                         f"{_fig(a['overshoot_pct'])} / {_fig(i['overshoot_pct'])} | {'yes' if f['holds'] else 'no'} |")
    n_pick = sum(pick["fig4_24_holds"].values())
    lines += ["", f"Under the default reading the claim holds on {n_pick} of {len(steps)} steps. Readings under "
              f"which it holds on every step: {len(hold_all)} of {len(res['readings'])}"
              + (": " + ", ".join(f"`{r}`" for r in hold_all[:12]) + (" ..." if len(hold_all) > 12 else "")
                 if hold_all else "") + ". Per step, the readings under which it holds:", "",
              "| step | readings where the claim holds | of which candidates of the rule |", "|---|---|---|"]
    for w in steps:
        held = [r for r in res["readings"] if r["fig4_24_holds"].get(w)]
        cand = [r for r in held if r["scope"] in (["afismc"], ["baseline"])]
        lines.append(f"| {w} | {len(held)} | {len(cand)} |")
    lines += [""]
    return lines
