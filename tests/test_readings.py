"""The thesis's open choices as data (afismc/studies/readings.py), the rule that picks the default, and
every verdict the report draws from the readings map held to what this code measures now.

The map itself (experiments/readings.toml, 8,000+ runs) runs in `make report`; here: the axes and
their passages, the rule on made-up figures (each of its clauses can decide), a small readings
study through the command line from a folder of the user's own, the default reading against the
rule's pick in the committed report, the design set re-run under the default against the report's
counts, and Fig. 4.24 per step and joint (strict expected failures where the claim fails).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from afismc.config import to_dict
from afismc.controllers.afismc import READING_BASELINE, READING_DEFAULT, AFISMCConfig
from afismc.studies import readings as rd

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("readings")

ROOT = Path(__file__).resolve().parent.parent
REPORTED = json.loads((ROOT / "reports" / "readings.json").read_text())
BY_READING = {r["reading"]: r for r in REPORTED["readings"]}
CFG = rd.readings_from_dict({}, "test")


def test_every_open_choice_is_an_axis_with_passages():
    """The issue's list, each with its levels, and every level with the passage that allows it."""
    need = {"fis2_scales": 2, "fis2_sign": 3, "fis2_targets": 2, "gain_spread": 2, "sliding_surface": 2,
            "gain_filter": 2, "ism_switching": 2, "phi": 2, "control_period": 5, "plus_20": 4, "start": 2,
            "base_gains": 2}
    for name, n in need.items():
        assert len(rd.AXIS[name].levels) >= n, name
    for a in rd.AXES:
        assert a.scope in ("afismc", "shared", "setup") and a.question
        keys = [lv.key for lv in a.levels]
        assert len(set(keys)) == len(keys), a.name
        for lv in a.levels:
            assert lv.passage and lv.meaning, (a.name, lv.key)
            assert set(lv.overrides) <= {"ismc", "afismc", "case", "plus20", "table4_1"}, (a.name, lv.key)
    periods = [lv.overrides.get("case", {}).get("control_period_s", 0.001) for lv in rd.AXIS["control_period"].levels]
    assert min(periods) == 0.001 and max(periods) == 0.020
    plus = {lv.key for lv in rd.AXIS["plus_20"].levels}
    assert {"links+motor", "links", "a11+motor", "a11"} <= plus


def test_afismc_list_readings_prints_every_axis_and_the_rule():
    from click.testing import CliRunner

    from afismc.apps.cli import main

    r = CliRunner().invoke(main, ["list", "--readings"], terminal_width=250)
    assert r.exit_code == 0, r.output
    for a in rd.AXES:
        assert a.name in r.output
    assert "Fig. 4.11" in r.output and "eq. 3.55" in r.output and "The rule" in r.output


def _r(name, scope, wins, fair=10, calm=None, diverged=0, unfair=0, departs=0, geo=0.9, strict=None):
    return {"reading": name, "scope": scope, "choice": {}, "departures_from_print": departs,
            "design": {"cells": fair, "fair": fair, "wins": wins, "calm": fair if calm is None else calm,
                       "diverged": diverged, "afismc_unfair_alone": unfair, "geomean_rms_ratio": geo,
                       "verdict": {"wins": wins if strict is None else strict}}}


def test_the_rule_counts_at_or_below_and_says_what_strict_wins_would_pick():
    """The committed rule counts RMS at or below (ties included); the choice also names the reading
    that counting only wins beyond the tie band would pick, so the report can say so."""
    got = rd.choose({"readings": [_r("baseline", ["baseline"], 5), _r("a", ["afismc"], 8, strict=3),
                                  _r("b", ["afismc"], 7, strict=6)]})
    assert (got["reading"], got["by_strict_wins"]) == ("a", "b")


def test_the_rule_on_made_up_figures():
    """Each clause of the rule decides somewhere: scope, divergence, calm, unfair-alone, wins,
    departures from the printed text, then the geometric mean."""
    base = [_r("baseline", ["baseline"], 5)]
    assert rd.choose({"readings": base + [_r("a", ["afismc"], 7)]})["reading"] == "a"
    assert rd.choose({"readings": base + [_r("shared", ["afismc", "shared"], 9)]})["reading"] == "baseline"
    assert rd.choose({"readings": base + [_r("d", ["afismc"], 9, diverged=1)]})["reading"] == "baseline"
    assert rd.choose({"readings": base + [_r("c", ["afismc"], 9, calm=9)]})["reading"] == "baseline"
    assert rd.choose({"readings": base + [_r("u", ["afismc"], 9, unfair=1)]})["reading"] == "baseline"
    tie = [_r("x", ["afismc"], 7, departs=2, geo=0.5), _r("y", ["afismc"], 7, departs=1, geo=0.8)]
    assert rd.choose({"readings": base + tie})["reading"] == "y"
    tie = [_r("x", ["afismc"], 7, geo=0.8), _r("y", ["afismc"], 7, geo=0.7)]
    assert rd.choose({"readings": base + tie})["reading"] == "y"
    assert rd.choose({"readings": [dict(_r("b", ["baseline"], 0), design={"cells": 0})]})["reading"] is None


def test_the_default_reading_is_the_rules_pick():
    """The package's AFISMC defaults are the reading the rule picked in the committed map, and the
    baseline is the reading the map started from."""
    pick = REPORTED["choice"]
    assert pick["reading"] and pick["reading"] in BY_READING
    defaults = to_dict(AFISMCConfig())
    work = rd.Work("w", "design", {})
    as_pick = rd.apply(pick["choice"], {"controller_params": {}}, "AFISMC", work)["controller_params"]
    as_base = rd.apply({}, {"controller_params": {}}, "AFISMC", work)["controller_params"]
    for key, value in as_pick.items():
        assert defaults[key] == value, key
    shared = set(READING_DEFAULT["ismc"])                  # phi_rule: a shared axis, as the files say
    assert set(READING_DEFAULT["afismc"]) - shared <= set(as_pick)
    for reading, got in ((READING_DEFAULT, as_pick), (READING_BASELINE, as_base)):
        for key, value in reading["afismc"].items():
            if key not in shared:
                assert got[key] == (list(value) if isinstance(value, tuple) else value), key
    assert REPORTED["rule"] == rd.RULE
    text = (ROOT / "experiments" / "readings.toml").read_text()
    assert "THE RULE, fixed before this study was first run" in text


@pytest.fixture(scope="module")
def default_runs():
    """The design set and Fig. 4.24's steps under the default reading, as the map ran them."""
    from afismc.experiment import load_experiment
    from afismc.sim.case import case_from_dict
    from afismc.sim.simulate import run_batch
    from afismc.studies.sweep import run_seed

    ws = rd.works(CFG, ROOT / "experiments", "experiments/readings.toml", load_experiment)
    seed = run_seed(load_experiment(ROOT / "experiments" / CFG.design).study.seed, 0)     # the map's run k = 0
    choice = REPORTED["choice"]["choice"]
    cases = [case_from_dict({}, rd.apply(choice, w.cases[c], c, w) | {"name": f"{w.label} {c}", "seed": seed},
                            check=False) for w in ws for c in ("ISMC", "AFISMC")]
    res = run_batch(cases)
    out = {}
    for i, w in enumerate(ws):
        for j, c in enumerate(("ISMC", "AFISMC")):
            k = 2 * i + j
            out.setdefault(w.label, {})[c] = {m: (v.tolist() if v.ndim > 1 else v)[k]
                                              for m, v in res.metrics.items()} | {"ok": bool(res.ok[k])}
    return out


def _scalar(x):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def test_the_design_set_under_the_default_gives_the_reported_counts(default_runs):
    from afismc.studies.claims import judge

    d = BY_READING[REPORTED["choice"]["reading"]]["design"]
    cells = [judge({k: _scalar(v) if not isinstance(v, list) else v for k, v in r["AFISMC"].items()},
                   {k: _scalar(v) if not isinstance(v, list) else v for k, v in r["ISMC"].items()},
                   CFG.max_saturation, CFG.max_chattering_ratio)
             for w, r in default_runs.items() if w.startswith("design: ")]
    fair = [c for c in cells if c["fair"]]
    assert (len(cells), len(fair), sum(c["win"] for c in fair), sum(c["calm"] for c in fair)) == \
        (d["cells"], d["fair"], d["wins"], d["calm"])


def _fig424_params():
    steps = BY_READING[REPORTED["choice"]["reading"]]["fig4_24"]
    out = []
    for w, v in steps.items():
        for j, fig in v["joints"].items():
            a, i = fig["afismc"], fig["ismc"]
            why = (f"under the default reading, {w}, joint {j}: AFISMC rise {a['rise_time_s']} s, settling "
                   f"{a['settling_time_s']} s, undershoot {a['undershoot_pct']} %; ISMC {i['rise_time_s']} s, "
                   f"{i['settling_time_s']} s, {i['undershoot_pct']} %")
            marks = () if fig["holds"] else (pytest.mark.xfail(strict=True, reason="the claim fails: " + why),)
            out.append(pytest.param(w, j, id=f"{w}, joint {j}", marks=marks))
    return out


@pytest.mark.parametrize("work, joint", _fig424_params())
def test_fig_4_24_per_step_and_joint_under_the_default(default_runs, work, joint):
    """Fig. 4.24's claim (AFISMC: lower rise and settling time, undershoot not higher) on one
    joint of one step; the numbers equal the report's."""
    j = int(joint) - 1
    a, i = default_runs[work]["AFISMC"], default_runs[work]["ISMC"]
    reported = BY_READING[REPORTED["choice"]["reading"]]["fig4_24"][work]["joints"][joint]
    for k in ("rise_time_s", "settling_time_s", "undershoot_pct"):
        for got, want in ((a[k][j], reported["afismc"][k]), (i[k][j], reported["ismc"][k])):
            assert (want is None and np.isnan(got)) or np.isclose(got, want, rtol=1e-9, atol=1e-12), k
    assert a["rise_time_s"][j] < i["rise_time_s"][j]
    assert a["settling_time_s"][j] < i["settling_time_s"][j]
    assert a["undershoot_pct"][j] <= i["undershoot_pct"][j]


def test_a_small_readings_study_from_the_users_folder(tmp_path):
    """A readings file of one's own through the CLI: the grid and the one-at-a-time levels run,
    "+20 %" reaches the +20 % rows only, the Table 4.1 score is the worst row's |log2| ratio."""
    exp = ROOT / "experiments"
    for name in ("table4_1.toml", "step_compare.toml"):
        (tmp_path / name).write_text((exp / name).read_text().replace("duration_s = 10.0", "duration_s = 0.5")
                                     .replace("duration_s = 3.0", "duration_s = 0.5"))
    (tmp_path / "mine.toml").write_text(
        '[readings]\nwork = ["table4_1", "steps"]\nstep_heights_rad = [0.05]\ngrid = ["fis2_sign"]\n'
        'one_at_a_time = ["plus_20"]\n[[cases]]\nname = "x"\ncontroller = "ismc"\n')
    r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", "mine.toml", "--out", "out"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((tmp_path / "out" / "mine" / "readings.json").read_text())
    names = [x["reading"] for x in res["readings"]]
    assert names[:3] == ["baseline", "fis2_sign=project", "fis2_sign=thesis"]
    assert "plus_20=a11+motor" in names and "2019-literal" in names
    assert res["choice"]["reading"] is None                      # no design set: the rule does not apply
    for x in res["readings"]:
        t = x["table4_1"]
        assert np.isclose(t["score"], max(abs(math.log2(t["rms_rad"][k] / rd.THESIS_41[k])) for k in rd.THESIS_41))
    from afismc.experiment import load_experiment
    plan = load_experiment(tmp_path / "mine.toml").study
    for i in range(plan.n_runs):
        lab, c = plan.labels(i), plan.cells[i]
        a11 = lab["reading"] in ("plus_20=a11+motor", "plus_20=a11") and lab["work"] == "Table 4.1 +20 %"
        assert (c.plant.armature_kg_m2 == (rd.A11_PLUS_20_KG_M2, 0.0, 0.0)) == a11, lab
    assert (tmp_path / "out" / "mine" / "readings.png").stat().st_size > 10_000


def test_a_readings_axis_that_does_not_exist_is_refused(tmp_path):
    from afismc.errors import ConfigError
    from afismc.experiment import load_experiment

    (tmp_path / "bad.toml").write_text('[readings]\ngrid = ["fis2_colour"]\n[[cases]]\nname = "x"\n'
                                       'controller = "ismc"\n')
    with pytest.raises(ConfigError, match=r"bad.toml.*readings.grid.*'fis2_colour'.*allowed: 'fis2_scales'"):
        load_experiment(tmp_path / "bad.toml")
    (tmp_path / "bad2.toml").write_text('[readings]\nwork = ["design"]\ndesign = "nope.toml"\n[[cases]]\n'
                                        'name = "x"\ncontroller = "ismc"\n')
    with pytest.raises(ConfigError, match="nope.toml"):
        load_experiment(tmp_path / "bad2.toml")
    every = ", ".join(f'"{a.name}"' for a in rd.AXES)
    (tmp_path / "huge.toml").write_text(f'[readings]\ngrid = [{every}]\n[[cases]]\nname = "x"\ncontroller = "ismc"\n')
    with pytest.raises(ConfigError, match=r"huge.toml.*'readings.grid' crosses [\d,]+ readings; "
                                          r"allowed: at most 20,000"):
        load_experiment(tmp_path / "huge.toml")


def test_the_swapped_targets_exchange_the_two_tables():
    """fis2_targets = swapped: Table 3.4's output schedules the gain on e (Ki's slot) and Table 3.5's
    the gain on de, with the gains unfiltered so the schedule shows directly."""
    from afismc.controllers import Context, make_controller
    from afismc.robots import make_belief

    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, np.full(3, 50.0))
    rng = np.random.default_rng(3)
    q, dq = rng.normal(0, 0.5, (2, 5, 3))
    qd, dqd = q - rng.normal(0, 0.05, (5, 3)), dq - rng.normal(0, 0.5, (5, 3))
    out = {}
    for targets in ("as_named", "swapped"):
        c = make_controller("afismc", {"fis2_targets": targets, "gain_filter": "none"}, ctx)
        c.reset(5)
        c(q, dq, qd, dqd, np.zeros((5, 3)))
        p = c.params_tuple
        out[targets] = ((c.signals["kp"] / p.kp0_per_s - 1) / p.spread_kp,
                        (c.signals["ki"] / p.ki0_per_s2 - 1) / p.spread_ki)
    assert np.allclose(out["as_named"][0], out["swapped"][1]) and np.allclose(out["as_named"][1], out["swapped"][0])
    assert not np.allclose(out["as_named"][0], out["as_named"][1])


def test_a_steps_moving_joints_are_read_from_its_case_on_the_arms_own_joints():
    """Issue 30, item 7: Fig. 4.24's verdict judged the joints named in a label, three of them
    whatever the arm; now the joints whose step height is not 0, on the case's own arm."""
    from afismc.sim.case import case_from_dict

    six = case_from_dict({}, {"name": "s", "controller": "ismc", "plant": {"model": "puma560"},
                              "reference": {"kind": "step", "height_rad": [0.1]}})
    assert rd._moving_joints(six) == [0, 1, 2, 3, 4, 5]
    one = case_from_dict({}, {"name": "s", "controller": "ismc", "plant": {"model": "puma560"},
                              "reference": {"kind": "step", "height_rad": [0.0, 0.0, 0.0, 0.0, 0.1, 0.0]}})
    assert rd._moving_joints(one) == [4]
