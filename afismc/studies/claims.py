"""A claims matrix read out: one controller against a baseline in every cell of a sweep, fairly.

An experiment file's ``[claims]`` table names the sweep axis that holds the controllers, the
subject (AFISMC), the baseline (ISMC), ablations and context controllers.  From the study's
table, per cell of the other axes (reference x start x uncertainty):

* each controller's RMS error, max |e|, chattering (total variation of the torque per second)
  and saturation fraction;
* the subject/baseline ratios of RMS and chattering; the cell is *fair* when neither the
  subject nor the baseline saturates the motors more than ``max_saturation`` of the time, and
  only fair cells are counted: *at or below* is subject RMS <= baseline RMS, *calm* is subject
  chattering <= ``max_chattering_ratio`` x the baseline's;
* the verdict against the baseline and against each ``equal_effort`` baseline (and of each
  ablation against the baseline, and of the ``equal_budget`` pair: both laws tuned alike): wins /
  ties / losses with the declared tie band and resolution floor, the sign test and the
  geometric-mean RMS ratio with a bootstrap interval over whole references (:mod:`afismc.studies.verdict`);
* cells that run the same case are counted once: a reference that starts at rest (a step, a
  quintic, a straight line) gives the same run from either start.

Writes ``claims.json`` (every cell, the counts, the ablation), ``claims.md`` (the tables) and
``claims.png`` (heat maps of the two ratios) next to the study's table.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from afismc.config import build, param, to_dict
from afismc.errors import ConfigError
from afismc.files import write_text
from afismc.plots import save_png
from afismc.sim.case import initial_state, reference_arrays
from afismc.sim.plant import active_joints
from afismc.studies import table as tbl
from afismc.studies import verdict
from afismc.studies.sweep import StudyPlan


@dataclass(frozen=True)
class ClaimsConfig:
    """The ``[claims]`` table of a sweep: who is compared with whom, and what counts."""
    axis: str = param("controller", doc="the sweep axis whose levels are the controllers")
    subject: str = param("AFISMC", doc="the level whose claim is tested")
    baseline: str = param("ISMC", doc="the level it is compared with")
    ablations: tuple[str, ...] = param((), empty_ok=True, doc="levels compared with the baseline too")
    context: tuple[str, ...] = param((), empty_ok=True, doc="levels shown beside them, not counted")
    max_saturation: float = param(0.05, ge=0.0, le=1.0, doc="a cell where the subject or the baseline "
                                  "saturates more than this fraction of samples is unfair, 1")
    max_chattering_ratio: float = param(1.5, gt=0.0, doc="calm: subject chattering <= this x the baseline's, 1")
    equal_effort: tuple[str, ...] = param((), empty_ok=True, doc="further baselines the subject's verdict is "
                                          "stated against (ISMC with the subject's switching slope, tuned ones)")
    equal_budget: tuple[str, ...] = param((), empty_ok=True, doc="two levels, a subject and a baseline each "
                                          "tuned with one budget (AFISMC tuned, ISMC tuned): their verdict too")
    tie_band: float = param(verdict.TIE_BAND, ge=0.0, le=1.0, doc="a cell whose two RMS errors are within "
                            "this fraction of each other is a tie, 1")
    resolution_floor_rad: float = param(verdict.RESOLUTION_FLOOR_RAD, ge=0.0, doc="a cell whose two RMS errors "
                                        "are both below this is a tie, rad")
    group_axis: str = param("reference", doc="the sweep axis whose levels the bootstrap resamples whole")


def claims_from_dict(data: dict, plan: StudyPlan | None, where: str) -> ClaimsConfig:
    """The ``[claims]`` table, checked against the sweep's axes and levels."""
    cfg = build(ClaimsConfig, data, where=where, prefix="claims.")
    if plan is None or plan.kind != "sweep":
        raise ConfigError(f"{where}: a [claims] table needs a [sweep] to read")
    axes = {a.name: a for a in plan.axes}
    if cfg.axis not in axes:
        raise ConfigError(f"{where}: key 'claims.axis' = {cfg.axis!r} is not a sweep axis; allowed: "
                          + ", ".join(repr(a) for a in axes))
    labels = axes[cfg.axis].labels
    for key in ("subject", "baseline"):
        if getattr(cfg, key) not in labels:
            raise ConfigError(f"{where}: key 'claims.{key}' = {getattr(cfg, key)!r} is not a level of axis "
                              f"{cfg.axis!r}; allowed: " + ", ".join(repr(x) for x in labels))
    if cfg.group_axis not in axes or cfg.group_axis == cfg.axis:
        raise ConfigError(f"{where}: key 'claims.group_axis' = {cfg.group_axis!r} is not a sweep axis other than "
                          f"{cfg.axis!r}; allowed: " + ", ".join(repr(a) for a in axes if a != cfg.axis))
    if len(cfg.equal_budget) not in (0, 2):
        raise ConfigError(f"{where}: key 'claims.equal_budget' has {len(cfg.equal_budget)} levels; allowed: none, or "
                          "two (the tuned subject, then the tuned baseline)")
    for key in ("ablations", "context", "equal_effort", "equal_budget"):
        for v in getattr(cfg, key):
            if v not in labels:
                raise ConfigError(f"{where}: key 'claims.{key}' names {v!r}, not a level of axis {cfg.axis!r}; "
                                  "allowed: " + ", ".join(repr(x) for x in labels))
    return cfg


METRICS = ("rms_rad", "max_abs_error_rad", "chattering_nm_per_s", "saturation_fraction")


def same_run_key(case) -> str:
    """What decides a run, but its name: cells with equal keys run the same case (a step's
    two starts, for one)."""
    n = len(active_joints(case.plant))
    q, dq, _ = reference_arrays(case.reference, case.n_steps, case.control_period_s, n)
    q0, dq0 = initial_state(case, q, dq)
    d = to_dict(dataclasses.replace(case, name="", start="on_reference"))
    state = [(np.asarray(x, dtype=float) + 0.0).tolist() for x in (q0, dq0)]       # + 0.0: -0.0 is 0.0
    return json.dumps([d, state], sort_keys=True)


def judge(s: dict | None, b: dict | None, max_saturation: float, max_chattering_ratio: float) -> dict:
    """One cell's verdict from the subject's and the baseline's metrics (``rms_rad``,
    ``chattering_nm_per_s``, ``saturation_fraction``, ``ok``): ``fair`` (both ran and neither
    saturates more than ``max_saturation``) and, where both ran, the ratios, ``win`` (subject RMS
    <= baseline RMS: *at or below*, ties included; :mod:`afismc.studies.verdict` separates them) and
    ``calm`` (subject chattering <= ``max_chattering_ratio`` x baseline's)."""
    valid = bool(s and b and s["ok"] and b["ok"] and None not in (s["rms_rad"], b["rms_rad"]))
    out: dict = {"fair": False}
    if s is not None and b is not None and valid:
        out["fair"] = s["saturation_fraction"] <= max_saturation and b["saturation_fraction"] <= max_saturation
        out["rms_ratio"] = max(s["rms_rad"], 1e-300) / max(b["rms_rad"], 1e-300)   # both exact (0): 1
        out["chattering_ratio"] = s["chattering_nm_per_s"] / max(b["chattering_nm_per_s"], 1e-300)
        out["win"] = s["rms_rad"] <= b["rms_rad"]
        out["calm"] = s["chattering_nm_per_s"] <= max_chattering_ratio * b["chattering_nm_per_s"]
    return out


def analyse(plan: StudyPlan, cfg: ClaimsConfig, out: Path) -> dict:
    """Read the study table in ``out``; write and return the claims (see the module docstring)."""
    t = tbl.read(out).to_pydict()
    t |= {a.name: t[a.label_column] for a in plan.axes}          # each axis by name, as its labels
    other = [a.name for a in plan.axes if a.name != cfg.axis]
    rows: dict[tuple, dict] = {}
    seen: dict[str, tuple] = {}
    for i in range(len(t["run"])):
        if t["k"][i] != 0:
            continue                       # one seed per cell is the matrix; more seeds: see the table
        key = tuple(t[a][i] for a in other)
        ctrl = t[cfg.axis][i]
        rows.setdefault(key, {})[ctrl] = {m: t[m][i] for m in METRICS} | {"ok": t["ok"][i]}
        if ctrl == cfg.subject:
            same = same_run_key(plan.case(t["run"][i]))
            rows[key]["_duplicate_of"] = seen.get(same)
            seen.setdefault(same, key)
    cells: list[dict] = []
    counts: dict = {"cells": 0, "duplicates": 0, "fair": 0, "at_or_below": 0, "calm": 0,
                         "ablation": {a: {"wins_vs_baseline": 0, "subject_beats": 0} for a in cfg.ablations}}
    for key, by in rows.items():
        dup = by.pop("_duplicate_of", None)
        s, b = by.get(cfg.subject), by.get(cfg.baseline)
        cell = {"levels": dict(zip(other, key)), "by_controller": by,
                "duplicate_of": dict(zip(other, dup)) if dup else None}
        counts["cells"] += 1
        if dup:
            counts["duplicates"] += 1
            cells.append(cell)
            continue
        cell |= judge(s, b, cfg.max_saturation, cfg.max_chattering_ratio)
        fair = cell["fair"]
        if fair:
            counts["fair"] += 1
            counts["at_or_below"] += cell["win"]
            counts["calm"] += cell["calm"]
            for a in cfg.ablations:
                ab = by.get(a)
                if ab and ab["ok"] and ab["rms_rad"] is not None and s is not None and b is not None:
                    counts["ablation"][a]["wins_vs_baseline"] += ab["rms_rad"] <= b["rms_rad"]
                    counts["ablation"][a]["subject_beats"] += s["rms_rad"] <= ab["rms_rad"]
        cells.append(cell)
    counts["verdict"] = verdicts(cells, cfg)
    reading: dict[str, dict] = {}
    for c, case in enumerate(plan.cells):
        reading.setdefault(plan.labels(c * plan.runs)[cfg.axis], to_dict(case.controller_params))
    result = {"config": to_dict(cfg), "axes": {a.name: list(a.labels) for a in plan.axes}, "counts": counts,
              "reading": reading, "cells": cells}
    write_text(out / "claims.json", json.dumps(result, indent=2, allow_nan=False))
    write_text(out / "claims.md", markdown(result))
    heatmaps(result, out / "claims.png")
    return result


def verdicts(cells: list[dict], cfg: ClaimsConfig) -> dict:
    """The subject's verdict against the baseline and each equal-effort baseline, and each
    ablation's against the baseline, over the cells fair for that pair and run once; each cell's
    outcome is written into it (``outcome``: {baseline: "win" | "tie" | "loss"})."""
    pairs = ([(cfg.subject, b) for b in (cfg.baseline, *cfg.equal_effort)] + [(a, cfg.baseline) for a in cfg.ablations]
             + ([tuple(cfg.equal_budget)] if cfg.equal_budget else []))
    out: dict = {}
    for subj, base in pairs:
        used = fair_cells([c for c in cells if not c["duplicate_of"]], subj, base, cfg)
        v = pair_verdict(used, subj, base, cfg)
        for cell, o in zip(used, v.pop("outcomes")):
            if subj == cfg.subject:
                cell.setdefault("outcome", {})[base] = o
        out[f"{subj} vs {base}"] = v | {"subject": subj, "baseline": base}
    return out


def fair_cells(cells: list[dict], a: str, b: str, cfg: ClaimsConfig) -> list[dict]:
    """The cells fair for the pair (a, b) (:func:`judge`), in order."""
    return [c for c in cells if judge(c["by_controller"].get(a), c["by_controller"].get(b),
                                      cfg.max_saturation, cfg.max_chattering_ratio)["fair"]]


def pair_verdict(fair: list[dict], a: str, b: str, cfg: ClaimsConfig) -> dict:
    """``a``'s verdict against ``b`` over ``fair`` cells (:func:`afismc.studies.verdict.compare`:
    the bootstrap resamples ``cfg.group_axis``'s levels whole), with its per-cell ``outcomes``."""
    return verdict.compare([c["by_controller"][a]["rms_rad"] for c in fair],
                           [c["by_controller"][b]["rms_rad"] for c in fair],
                           [c["levels"][cfg.group_axis] for c in fair],
                           band=cfg.tie_band, floor=cfg.resolution_floor_rad)


def verdict_map(result: dict, cfg: ClaimsConfig, along: tuple[str, ...], ideal: dict[str, str],
                chatter_factor: float = 10.0) -> list[dict]:
    """The verdicts split by the levels of the axes ``along`` (a study of the plant's realism:
    delay, lag, sensing): one row per combination, with

    * ``verdict``: the subject's against the baseline and each equal-effort baseline (keyed by the
      baseline), and the equal-budget pair's (keyed "A vs B"), over that combination's fair cells
      run once (:mod:`afismc.studies.verdict`);
    * ``median_chattering_nm_per_s``: each law's median chattering over its fair cells (those
      fair for the subject and it; the subject's: with the baseline; the tuned subject's: with
      the tuned baseline), N m/s;
    * ``chatters``: per law, in how many of them it *chatters*: its chattering exceeds
      ``chatter_factor`` x its own in the same cell of the ``ideal`` combination (``along`` axis ->
      level, the plant without the added dynamics); ``calm``: per law, whether it chatters in none
      (None without a fair cell).
    """
    for a in along:
        if a not in result["axes"] or ideal.get(a) not in result["axes"][a]:
            raise ValueError(f"axis {a!r} or its ideal level {ideal.get(a)!r} is not in the study "
                             f"(axes: {sorted(result['axes'])})")
    bases = (cfg.baseline, *cfg.equal_effort)
    pairs = {b: (cfg.subject, b) for b in bases}
    own_pair = {cfg.subject: (cfg.subject, cfg.baseline)} | {b: (cfg.subject, b) for b in bases}
    if cfg.equal_budget:
        tuned_subject, tuned_base = cfg.equal_budget
        pairs[f"{tuned_subject} vs {tuned_base}"] = (tuned_subject, tuned_base)
        own_pair[tuned_subject] = (tuned_subject, tuned_base)
    laws = tuple(own_pair)
    cells = [c for c in result["cells"] if not c["duplicate_of"]]
    index = {tuple(c["levels"][a] for a in result["axes"] if a != cfg.axis): c for c in result["cells"]}

    def ideal_of(cell: dict) -> dict | None:
        levels = cell["levels"] | ideal
        c = index.get(tuple(levels[a] for a in result["axes"] if a != cfg.axis))
        while c is not None and c["duplicate_of"]:
            d = c["duplicate_of"]
            c = index.get(tuple(d[a] for a in result["axes"] if a != cfg.axis))
        return c

    rows = []
    for combo in itertools.product(*(result["axes"][a] for a in along)):
        mine = [c for c in cells if all(c["levels"][a] == v for a, v in zip(along, combo))]
        row: dict = {"levels": dict(zip(along, combo)), "verdict": {}, "median_chattering_nm_per_s": {},
                     "chatters": {}, "calm": {}}
        for key, (a, b) in pairs.items():
            v = pair_verdict(fair_cells(mine, a, b, cfg), a, b, cfg)
            v.pop("outcomes")
            row["verdict"][key] = v
        for law in laws:
            ran = fair_cells(mine, *own_pair[law], cfg)              # a law's fair cells: its pair's
            chat = [c["by_controller"][law]["chattering_nm_per_s"] for c in ran]
            row["median_chattering_nm_per_s"][law] = float(np.median(chat)) if chat else None
            n = 0
            for c in ran:
                ref = ideal_of(c)
                own = ((ref or {}).get("by_controller", {}).get(law) or {}).get("chattering_nm_per_s")
                n += own is not None and c["by_controller"][law]["chattering_nm_per_s"] > chatter_factor * own
            row["chatters"][law] = n
            row["calm"][law] = n == 0 if ran else None           # no fair cell: no verdict
        rows.append(row)
    return rows


def _g(x, d=3):
    return "—" if x is None else f"{x:.{d}g}"


def markdown(result: dict) -> str:
    """The claims as markdown: the counts, the ablation, and one row per cell."""
    cfg, c = result["config"], result["counts"]
    subj, base = cfg["subject"], cfg["baseline"]
    fair = max(c["fair"], 1)
    lines = [f"{c['cells']} cells ({c['duplicates']} run the same case as another and are counted once), "
             f"{c['fair']} fair (neither {subj} nor {base} saturates more than {cfg['max_saturation']:.0%}).", "",
             *(f"- {verdict.sentence(v, v['subject'], v['baseline'])}" for v in c["verdict"].values()),
             f"- {subj} RMS ≤ {base} RMS (ties included): {c['at_or_below']} of {c['fair']} "
             f"({c['at_or_below'] / fair:.0%})",
             f"- {subj} chattering ≤ {cfg['max_chattering_ratio']:g} × {base}'s: **{c['calm']} of {c['fair']}** "
             f"({c['calm'] / fair:.0%})"]
    for a, v in c["ablation"].items():
        lines.append(f"- {a} RMS ≤ {base} RMS: {v['wins_vs_baseline']} of {c['fair']}; {subj} ≤ {a}: "
                     f"{v['subject_beats']} of {c['fair']}")
    names = [base, subj] + list(cfg["ablations"]) + list(cfg["context"])
    axes = [a for a in result["axes"] if a != cfg["axis"]]
    lines += ["", "| " + " | ".join(axes) + " | " + " | ".join(f"{n} RMS (rad)" for n in names)
              + f" | RMS ratio | chattering {base} (N·m/s) | chattering {subj} | ratio | max sat. | fair |",
              "|" + "---|" * (len(axes) + len(names) + 6)]
    for cell in result["cells"]:
        if cell["duplicate_of"]:
            continue
        by = cell["by_controller"]
        sat = max((by[n]["saturation_fraction"] or 0.0) for n in (subj, base) if n in by)
        lines.append("| " + " | ".join(cell["levels"][a] for a in axes) + " | "
                     + " | ".join(_g(by.get(n, {}).get("rms_rad")) for n in names)
                     + f" | {_g(cell.get('rms_ratio'))} | {_g(by[base]['chattering_nm_per_s'])} | "
                       f"{_g(by[subj]['chattering_nm_per_s'])} | {_g(cell.get('chattering_ratio'))} | "
                       f"{sat:.1%} | {'yes' if cell.get('fair') else '**no**'} |")
    return "\n".join(lines) + "\n"


def heatmaps(result: dict, path: Path) -> Path:
    """Two heat maps, log2 of the subject/baseline RMS ratio and chattering ratio; unfair cells grey."""
    import matplotlib

    from afismc.plots import subplots

    cfg = result["config"]
    axes = [a for a in result["axes"] if a != cfg["axis"]]
    col_axis, row_axes = axes[-1], axes[:-1]
    cols = result["axes"][col_axis]
    cells = [c for c in result["cells"] if not c["duplicate_of"]]
    row_keys = sorted({tuple(c["levels"][a] for a in row_axes) for c in cells},
                      key=lambda k: [result["axes"][a].index(v) for a, v in zip(row_axes, k)])
    fig, panels = subplots(1, 2, figsize=(15, 0.32 * len(row_keys) + 2.5))
    for ax, key, title in ((panels[0], "rms_ratio", f"log2 RMS {cfg['subject']} / {cfg['baseline']}"),
                           (panels[1], "chattering_ratio", f"log2 chattering {cfg['subject']} / {cfg['baseline']}")):
        grid = np.full((len(row_keys), len(cols)), np.nan)
        for c in cells:
            r = row_keys.index(tuple(c["levels"][a] for a in row_axes))
            j = cols.index(c["levels"][col_axis])
            if c.get("fair") and c.get(key):
                grid[r, j] = np.log2(c[key])
        lim = max(1.0, float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 1.0)
        cmap = matplotlib.colormaps["RdBu_r"].copy()
        cmap = cmap.with_extremes(bad="#bbbbbb")
        im = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=-lim, vmax=lim, aspect="auto")
        ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right", fontsize=8)
        ax.set_yticks(range(len(row_keys)), [", ".join(k) for k in row_keys], fontsize=7)
        ax.set_title(title + " (blue: lower; grey: unfair or duplicate)", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.6)
    fig.tight_layout()
    return save_png(fig, path, 90)
