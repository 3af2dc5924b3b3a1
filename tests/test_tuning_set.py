"""Tuning on a set (``tuning.tuning_set``): the equal-effort baselines' procedure, from a user's
folder through the CLI, its refusals, and its score against the set's runs done by hand."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from afismc.errors import ConfigError
from afismc.experiment import experiment_from_data, load_experiment

SET = """
[sweep]
runs = 1
seed = 1
[defaults]
duration_s = 0.3
control_period_s = 0.001
belief = "corrected"
[[cases]]
name = "set"
controller = "ismc"
[[sweep.axes]]
name = "controller"
[[sweep.axes.levels]]
label = "ISMC"
controller = "ismc"
[[sweep.axes.levels]]
label = "AFISMC"
controller = "afismc"
[[sweep.axes]]
name = "reference"
[[sweep.axes.levels]]
label = "ramp"
reference = { kind = "ramp", rate_rad_s = [0.3] }
[[sweep.axes.levels]]
label = "step"
reference = { kind = "step", height_rad = [0.05] }
[[sweep.axes]]
name = "start"
[[sweep.axes.levels]]
label = "on"
start = "on_reference"
[[sweep.axes.levels]]
label = "rest"
start = "at_rest_on_reference"
"""

TUNE = """
[tuning]
cases = ["ISMC"]
budget = 3
seed = 0
tuning_set = "set.toml"
[defaults]
belief = "corrected"
[[cases]]
name = "ISMC"
controller = "ismc"
"""


@pytest.fixture()
def folder(tmp_path):
    (tmp_path / "set.toml").write_text(SET)
    (tmp_path / "tune.toml").write_text(TUNE)
    return tmp_path


def test_a_trial_scores_the_geometric_mean_over_the_distinct_cells(folder):
    from afismc.sim.simulate import run_case
    from afismc.studies.tuning import score_set, set_cases

    exp, tset = load_experiment(folder / "tune.toml"), load_experiment(folder / "set.toml")
    case = exp.cases[0]
    runs = set_cases(case, tset.study.cells, case.controller_params)
    # 2 controllers x 2 references x 2 starts, one controller now, a step's two starts one run: 3
    assert len(runs) == 3 and {r.controller for r in runs} == {"ismc"}
    value, got = score_set(runs, "rms_rad", 0.05)
    by_hand = [run_case(r).metrics["rms_rad"] for r in runs]
    assert got["values"] == pytest.approx(by_hand, rel=1e-12)
    assert value == pytest.approx(math.exp(np.mean(np.log(by_hand))), rel=1e-12)


def test_tune_on_a_set_through_the_cli_from_a_users_folder(folder):
    r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "tune", "tune.toml", "--out", "runs"],
                       cwd=folder, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads((folder / "runs" / "tune" / "tuning.json").read_text())
    res = out["results"][0]
    assert out["tuning"]["tuning_set"] == "set.toml" and len(res["trace"]) == 3
    assert res["best_value"] <= res["start_value"] and set(res["tuned"]) == {"kp_per_s", "ki_per_s2", "gamma_nm"}
    assert "kp_per_s = " in r.stdout


@pytest.mark.parametrize("change, match", [
    ('tuning_set = "set.toml"', "both given"),
    ("budget = 3\n", "pruning"),
    ("nothing", "no such file"),
])
def test_a_tuning_set_is_refused_with_its_key(folder, change, match):
    text = TUNE
    if match == "both given":
        text = text.replace(change, change + '\nreference = { kind = "ramp" }')
    elif match == "pruning":
        text = text.replace(change, change + "pruning = true\n")
    else:
        text = text.replace('"set.toml"', '"nothing.toml"')
    import tomllib

    with pytest.raises(ConfigError, match=match) as err:
        experiment_from_data(tomllib.loads(text), folder / "tune.toml", text)
    assert "tuning." in str(err.value)


@pytest.mark.slow
def test_the_tuned_levels_of_the_claims_matrix_are_what_the_tuning_gives(tmp_path):
    """experiments/tuned_baselines.toml tuned again (seeded TPE, one worker: the same trials) gives
    the gains claims.toml, design_set.toml and realism.toml carry as "ISMC tuned" / "AFISMC tuned"
    (about 3 minutes on 2 cores)."""
    from afismc.studies.tuning import tune_experiment

    root = Path(__file__).resolve().parent.parent / "experiments"
    exp = load_experiment(root / "tuned_baselines.toml")
    got = {r["case"]: r["tuned"] for r in tune_experiment(exp, exp.tuning, tmp_path)["results"]}
    for name in ("claims", "design_set", "realism"):
        cells = load_experiment(root / f"{name}.toml").study
        for label, case in (("ISMC tuned", "ISMC"), ("AFISMC tuned", "AFISMC")):
            i = next(c for c in range(len(cells.cells)) if cells.labels(c * cells.runs)["controller"] == label)
            p = cells.cells[i].controller_params
            for key, value in got[case].items():
                assert getattr(p, key) == pytest.approx(tuple(value), rel=1e-5), (name, label, key)


def test_every_experiment_carrying_the_tuned_pair_carries_the_claims_matrix_numbers():
    """The tuned pair is one parameter set: every file that names it (a study's controller level or
    a case) holds claims.toml's gains (the slow test above ties those to the tuning itself)."""
    import tomllib

    root = Path(__file__).resolve().parent.parent / "experiments"

    def tuned(path):
        data = tomllib.loads(path.read_text())
        levels = [lv for ax in data.get("sweep", {}).get("axes", []) if ax["name"] == "controller"
                  for lv in ax["levels"]]
        named = [(lv["label"], lv.get("controller_params", {})) for lv in levels]
        named += [(c["name"].split("+")[0].split(" (")[0].replace("AFISM ", "AFISMC ").replace("ISM ", "ISMC "),
                   c.get("controller_params", {})) for c in data.get("cases", [])]
        return [(label, p) for label, p in named if label in ("ISMC tuned", "AFISMC tuned")]

    want = dict(tuned(root / "claims.toml"))
    assert set(want) == {"ISMC tuned", "AFISMC tuned"}
    files = set()
    for path in sorted(root.glob("*.toml")):
        for label, p in tuned(path):
            w = want[label]
            assert (p["kp_per_s"], p["ki_per_s2"]) == (w["kp_per_s"], w["ki_per_s2"]), (path.name, label)
            # one Gamma for every joint; the six-joint UR5e keeps its file's wrist ratio (x 1/5)
            g = [w["gamma_nm"][0]] * 3 + [round(w["gamma_nm"][0] / 5, 4)] * 3
            assert p["gamma_nm"] == (g if path.name == "heldout_ur5e.toml" else w["gamma_nm"]), (path.name, label)
            files.add(path.name)
    assert files >= {"claims.toml", "design_set.toml", "realism.toml", "heldout.toml", "heldout_puma560.toml",
                     "heldout_ur5e.toml", "table4_1_equal_effort.toml", "step_compare_equal_effort.toml"}


CHATTER = '''description = "tuning with a chattering bound"
[defaults]
duration_s = 0.5
[defaults.reference]
kind = "sine"
amplitude_rad = [0.2]
[[cases]]
name = "ismc"
controller = "ismc"
controller_params = { switching = "sign" }
[tuning]
cases = ["ismc"]
budget = 16
duration_s = 0.5
reference = {kind = "sine", amplitude_rad = [0.3], frequency_hz = [0.7]}
'''


def test_tuning_holds_chattering_below_its_bound_and_draws_the_front(tmp_path):
    """``max_chattering_nm_per_s``: the chosen gains chatter below the bound, measured again on a
    fresh run, where the unbounded tuning's choice (same seed, same budget) chatters above it;
    every trial's objective and chattering are kept and drawn with their Pareto front."""
    from afismc.sim.simulate import run_case
    from afismc.studies.tuning import pareto_front

    bound = 15000.0
    (tmp_path / "free.toml").write_text(CHATTER)
    (tmp_path / "bound.toml").write_text(CHATTER.replace("budget = 16",
                                                         f"budget = 16\nmax_chattering_nm_per_s = {bound}"))
    out = {}
    for name in ("free", "bound"):
        r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "tune", f"{name}.toml", "--out", "runs"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        out[name] = json.loads((tmp_path / "runs" / name / "tuning.json").read_text())["results"][0]
        assert (tmp_path / "runs" / name / "tuning-ismc-pareto.png").stat().st_size > 5000
        assert len(out[name]["trials"]) == 16 and all(t["chattering_nm_per_s"] > 0 for t in out[name]["trials"])
    case = load_experiment(tmp_path / "free.toml").cases[0]
    again = {}
    for name, r in out.items():
        params = dataclasses.replace(case.controller_params, **{k: tuple(v) for k, v in r["tuned"].items()})
        tuned = dataclasses.replace(case, controller_params=params, reference=load_experiment(
            tmp_path / "free.toml").tuning.reference, duration_s=0.5)
        again[name] = run_case(tuned).metrics["chattering_nm_per_s"]
        assert again[name] == pytest.approx(r["trials"][r["best_index"]]["chattering_nm_per_s"], rel=1e-12)
    assert again["free"] > bound >= again["bound"]
    assert out["free"]["best_value"] < out["bound"]["best_value"]          # the bound costs accuracy
    pts = [(1.0, 5.0), (2.0, 1.0), (0.5, 9.0), (3.0, 2.0), (2.0, 1.0)]
    assert pareto_front(pts) == [1, 0, 2]


def test_the_chattering_bound_is_the_constraint_of_every_sampler_with_one_worker_too(tmp_path):
    """With the default ``workers = 1`` the study's own sampler is Optuna's constrained TPE (it
    once got the plain one: only the extra workers' samplers knew the bound); without a bound it
    is the plain TPE."""
    import optuna

    from afismc.studies.tuning import _open_study

    for bound, constrained in ((None, False), (15000.0, True)):
        text = CHATTER if bound is None else CHATTER.replace("budget = 16",
                                                             f"budget = 16\nmax_chattering_nm_per_s = {bound}")
        (tmp_path / "t.toml").write_text(text)
        exp = load_experiment(tmp_path / "t.toml")
        study, _ = _open_study(exp.cases[0], exp.tuning, None, 0, optuna.pruners.NopPruner())
        assert isinstance(study.sampler, optuna.samplers.TPESampler)
        assert (study.sampler._constraints_func is not None) == constrained


def test_a_tuning_can_start_from_the_arm_itself(tmp_path):
    """``tuning.start = "arm"``: trial 0's switching gain per joint is half the belief's computed
    torque along the tuning reference (Table 4.1's +20 % links and -20 % motors), within 1-50 %
    of each limit, computed here by hand from the belief; a law without gamma_nm is refused."""
    from afismc.controllers import controller_config
    from afismc.robots import make_belief
    from afismc.sim import references
    from afismc.studies.tuning import tune_case, tuning_from_dict

    (tmp_path / "t.toml").write_text(CHATTER.replace('controller_params = { switching = "sign" }\n', ""))
    exp = load_experiment(tmp_path / "t.toml")
    cfg = tuning_from_dict({"cases": ["ismc"], "budget": 1, "sampler": "random", "duration_s": 0.5, "start": "arm",
                            "reference": {"kind": "sine", "amplitude_rad": [0.3], "frequency_hz": [0.7]}}, "t")
    r = tune_case(exp.cases[0], cfg)
    t = np.arange(500) * 0.001
    q, dq, ddq = references.sample(cfg.reference, t, 3, exp.cases[0].plant)
    b = make_belief("planar3", "corrected")
    tau0 = np.einsum("tij,tj->ti", b.mass_matrix(q), ddq) + b.bias(q, dq)
    expected = np.clip(0.5 * np.abs(tau0).max(axis=0), 0.5, 25.0)          # limit 50 N m
    np.testing.assert_allclose(r["tuned"]["gamma_nm"], expected, rtol=1e-12)
    assert not np.allclose(expected, 20.0)
    pid = dataclasses.replace(exp.cases[0], controller="pid", controller_params=controller_config("pid", {}))
    with pytest.raises(ConfigError, match="start = 'arm' sets the switching gain gamma_nm .* pid has none"):
        tune_case(pid, cfg)


def test_the_boundary_layer_and_the_rules_bound_are_searched_when_asked(tmp_path):
    """``search_also = ["phi_rad_s", "loop_gain_max"]``: ISMC's phi and the phi rule's largest loop
    product are searched with its gains (phi log-uniform within start / spread .. start x spread,
    the bound within 0.1 .. 1.9), and the best trial's values, put back in the case, give its
    score again; without the key neither is searched; a name the law does not offer is refused
    naming the key and what is allowed."""
    from afismc.controllers import controller_config
    from afismc.sim.simulate import run_case
    from afismc.studies.tuning import search_space, tune_case, tuning_from_dict

    (tmp_path / "t.toml").write_text(CHATTER.replace('controller_params = { switching = "sign" }\n', ""))
    case = load_experiment(tmp_path / "t.toml").cases[0]
    assert [d.key for d in search_space("ismc", case.controller_params)] == ["kp_per_s", "ki_per_s2", "gamma_nm"]
    base = {"cases": ["ismc"], "budget": 5, "duration_s": 0.5,
            "reference": {"kind": "sine", "amplitude_rad": [0.3], "frequency_hz": [0.7]}}
    cfg = tuning_from_dict(base | {"search_also": ["phi_rad_s", "loop_gain_max"]}, "t")
    r = tune_case(case, cfg)
    drawn = [t.params for t in r["study"].trials if "phi_rad_s" in t.params]
    assert len({p["phi_rad_s"] for p in drawn}) == len({p["loop_gain_max"] for p in drawn}) == 5
    assert all(0.025 <= p["phi_rad_s"] <= 2.5 and 0.1 <= p["loop_gain_max"] <= 1.9 for p in drawn)
    tuned = r["tuned"]
    assert set(tuned) == {"kp_per_s", "ki_per_s2", "gamma_nm", "phi_rad_s", "loop_gain_max"}
    params = dataclasses.replace(case.controller_params,
                                 **{k: tuple(v) if isinstance(v, list) else v for k, v in tuned.items()})
    again = run_case(dataclasses.replace(case, controller_params=params, reference=cfg.reference, duration_s=0.5))
    assert again.metrics["rms_rad"] == pytest.approx(r["best_value"], rel=1e-12)
    ctc = dataclasses.replace(case, controller="ctc", controller_params=controller_config("ctc", {}))
    for who, also, allowed in ((case, "kp_per_s", r"\['loop_gain_max', 'phi_rad_s'\]"), (ctc, "phi_rad_s", "nothing")):
        with pytest.raises(ConfigError, match=rf"^tuning.search_also = \['{also}'\]: .*; allowed: {allowed}"):
            tune_case(who, tuning_from_dict(base | {"search_also": [also]}, "t"))
    (tmp_path / "bad.toml").write_text(CHATTER.replace("budget = 16", 'budget = 16\nsearch_also = ["phi"]'))
    with pytest.raises(ConfigError, match=r"bad.toml: case 'ismc': tuning.search_also = \['phi'\]: .*allowed"):
        load_experiment(tmp_path / "bad.toml")               # refused as the file is read, naming it
