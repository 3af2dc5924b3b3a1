"""Studies: run k is the single run with the same draw; Monte Carlo and sweep files, the table, resume, the CLI."""

import dataclasses
import json
import textwrap
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from helpers import readme_duckdb_example

from afismc.apps.cli import main
from afismc.controllers import controller_config
from afismc.errors import ConfigError
from afismc.experiment import load_experiment
from afismc.sim.simulate import run_batch, run_case
from afismc.sim.uncertainty import UncertaintyConfig
from afismc.studies import study as mc
from afismc.studies import table as tbl

ROOT = Path(__file__).resolve().parent.parent

STUDY = """
description = "a small study"
[montecarlo]
runs = 6
seed = 4
[defaults]
duration_s = 0.3
[defaults.reference]
kind = "ramp"
q0_rad = [0.0, 0.3, -0.3]
rate_rad_s = [0.1, 0.1, 0.1]
[defaults.uncertainty]
param_spread = 0.2
[[cases]]
name = "AFISMC"
controller = "afismc"
[[cases]]
name = "ISMC"
controller = "ismc"
"""


def study_file(tmp_path, text=STUDY, name="study.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.mark.parametrize("controller", ["afismc", "ismc", "ctc", "fopid"])
def test_batch_run_equals_single_run(tmp_path, controller):
    """Every draw (masses, inertias, disturbance amplitudes, noise, input gain), every signal, bit for bit."""
    exp = load_experiment(study_file(tmp_path))
    unc = UncertaintyConfig(param_spread=0.2, input_gain_error=-0.1, disturbance="sine",
                            disturbance_nm=(1.0,), disturbance_spread=0.5, noise_q_rad=1e-5,
                            noise_dq_rad_s=1e-4)
    template = dataclasses.replace(exp.cases[0], uncertainty=unc, duration_s=0.4, controller=controller,
                                   controller_params=controller_config(controller, {}))
    cases = [dataclasses.replace(template, name=f"r{k}", seed=mc.run_seed(9, k)) for k in range(5)]
    res = run_batch(cases, record=True, threads=2)
    assert res.ok.all()
    scales = set()
    for k, case in enumerate(cases):
        single = run_case(case)
        for name, arr in single.signals.items():
            assert np.array_equal(arr, res.signals[name][k], equal_nan=True), name
        for key in mc.RUN_METRICS:
            assert res.metrics[key][k] == pytest.approx(single.metrics[key], rel=1e-12, abs=1e-300), key
        scales.add(tuple(res.link_scales[k]))
    assert len(scales) == 5                         # every run drew its own plant


def plan_cases(plan):
    return [plan.case(i) for i in range(plan.n_runs)]


def test_threads_change_nothing(tmp_path):
    exp = load_experiment(study_file(tmp_path))
    cases = plan_cases(exp.study)
    a = run_batch(cases, threads=1)
    b = run_batch(cases, threads=2)
    c = run_batch(cases, threads=3)
    for key in a.metrics:
        assert a.metrics[key].tobytes() == b.metrics[key].tobytes() == c.metrics[key].tobytes()


def test_a_batch_mixes_cases(tmp_path):
    """Each run is its own case: controllers, references and durations may differ."""
    exp = load_experiment(study_file(tmp_path))
    a, i = exp.cases
    mixed = [a, dataclasses.replace(i, duration_s=0.1), dataclasses.replace(a, seed=3)]
    res = run_batch(mixed)
    assert res.ok.all() and res.steps == 300
    assert res.metrics["rms_rad"][0] != res.metrics["rms_rad"][2]      # another draw
    assert res.metrics["rms_rad"][1] == pytest.approx(run_case(mixed[1]).metrics["rms_rad"], rel=1e-12)


def test_diverging_runs_are_marked_not_raised(tmp_path):
    exp = load_experiment(study_file(tmp_path))
    tmpl = exp.cases[0]
    slow = dataclasses.replace(tmpl.plant, max_joint_speed_rad_s=0.05)     # the ramp moves at 0.1 rad/s
    cases = [dataclasses.replace(tmpl, name=f"r{k}", seed=k, plant=slow) for k in range(3)]
    cases[1] = dataclasses.replace(cases[1], plant=tmpl.plant)
    res = run_batch(cases)
    assert list(res.ok) == [False, True, False]
    bad = ~res.ok
    assert np.all(np.isfinite(res.failed_at_s[bad])) and np.all(np.isnan(res.failed_at_s[~bad]))
    assert np.all(np.isnan(res.metrics["rms_rad"][bad])) and np.isfinite(res.metrics["rms_rad"][1])
    assert "beyond the bound" in res.errors[0] and res.errors[1] is None


def test_run_seeds_are_distinct_and_stable():
    seeds = [mc.run_seed(2019, k) for k in range(1000)]
    assert len(set(seeds)) == 1000
    assert seeds == [mc.run_seed(2019, k) for k in range(1000)]
    assert seeds[:5] != [mc.run_seed(2020, k) for k in range(5)]


def test_study_file_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown key 'montecarlo.run'; allowed keys here: case, chunk_runs, runs"):
        load_experiment(study_file(tmp_path, STUDY.replace("runs = 6", "run = 6")))
    with pytest.raises(ConfigError, match=r"montecarlo.case' = 'PID' is not a case; allowed: 'AFISMC', 'ISMC'"):
        load_experiment(study_file(tmp_path, STUDY.replace("seed = 4", "seed = 4\ncase = 'PID'")))
    with pytest.raises(ConfigError, match="draws nothing"):
        load_experiment(study_file(tmp_path, STUDY.replace("param_spread = 0.2", "param_spread = 0.0")))


def test_cli_study_writes_the_summary_contract(tmp_path):
    path = study_file(tmp_path)
    out = tmp_path / "runs"
    r = CliRunner().invoke(main, ["montecarlo", str(path), "--runs", "5", "--seed", "7", "--case", "ISMC",
                                  "--out", str(out)])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "study" / "summary.json").read_text())
    m = s["study"]
    assert (m["runs"], m["seed"], m["template_case"], m["failed"]) == (5, 7, "ISMC", 0)
    assert s["montecarlo"] == {"threads": 0, "sim_seconds_each": pytest.approx(0.3)}   # nothing "study" has
    for key in ("wall_seconds", "env_steps_per_s", "peak_rss_mb"):
        assert m[key] > 0
    assert set(s["percentiles"]) == set(mc.RUN_METRICS)
    p = s["percentiles"]["rms_rad"]
    assert p["min"] <= p["p5"] <= p["p50"] <= p["p95"] <= p["max"]
    assert [run["seed"] for run in s["runs"]] == [mc.run_seed(7, k) for k in range(5)]
    assert s["template_config"]["controller"] == "ismc"
    table = tbl.read(out / "study")
    assert table.num_rows == 5 and table.column("seed").to_pylist() == [mc.run_seed(7, k) for k in range(5)]
    assert (out / "study" / "histogram.png").stat().st_size > 10_000
    # `afismc run` on a file with [montecarlo] runs the study too
    r = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "runs2")])
    assert r.exit_code == 0, r.output
    s2 = json.loads((tmp_path / "runs2" / "study" / "summary.json").read_text())
    assert s2["study"]["runs"] == 6 and s2["study"]["template_case"] == "AFISMC"


def test_cli_rejects_bad_options(tmp_path):
    r = CliRunner().invoke(main, ["montecarlo", str(study_file(tmp_path)), "--runs", "0"])
    assert r.exit_code == 2 and "--runs' = 0 is out of range" in r.output


def test_the_ray_engine_without_ray_names_the_extra(tmp_path, monkeypatch):
    """Ray is an optional extra: without it, --engine ray is refused (exit 2) naming afismc[ray],
    before anything runs; the local engine needs no Ray."""
    import sys
    monkeypatch.setitem(sys.modules, "ray", None)            # `import ray` now raises ImportError
    path = study_file(tmp_path)
    r = CliRunner().invoke(main, ["montecarlo", str(path), "--runs", "2", "--engine", "ray", "--out",
                                  str(tmp_path / "runs")], terminal_width=200)
    assert r.exit_code == 2 and "pip install 'afismc[ray]'" in r.output, r.output
    assert not (tmp_path / "runs" / "study" / "table").exists()
    r = CliRunner().invoke(main, ["montecarlo", str(path), "--runs", "2", "--out", str(tmp_path / "runs")])
    assert r.exit_code == 0, r.output


@pytest.mark.slow
def test_bench_against_a_commit_measures_both_trees_alike(tmp_path):
    """make bench AGAINST=...'s plumbing at toy sizes: the commit exported and run beside this
    tree (the step, a warm afismc run ramp, the Monte Carlo), each figure for both sides, and the
    table lines; an unknown commit is refused naming it.  (About 2 min: the export compiles its
    kernels cold.)"""
    from afismc.apps.bench import _against_lines, bench_against, ramp_run_in
    from afismc.errors import ConfigError

    with pytest.raises(ConfigError, match="not-a-commit"):
        bench_against("not-a-commit", 8, quick=True, log=lambda *a: None)
    with pytest.raises(RuntimeError, match="ramp"):
        ramp_run_in(tmp_path, 1, warm_up=False)             # a tree without experiments/ramp.toml
    a = bench_against("HEAD", 8, quick=True, log=lambda *a: None)
    for key in ("step", "montecarlo", "ramp_run_s"):
        assert len(a[key]["old"]) == len(a[key]["new"]) >= 1, key
    assert a["ramp_run_s_old"] > 0 and a["ramp_run_s_new"] > 0
    lines = "\n".join(_against_lines(a))
    assert "warm `afismc run experiments/ramp.toml`" in lines and "Monte Carlo wall time" in lines


@pytest.mark.slow
def test_bench_quick_writes_the_contract(tmp_path):
    """The benchmark's own plumbing (sizes too small to measure anything); 45 s, so in the long
    suite that .ci/run runs after make test."""
    from afismc.apps.bench import run_bench

    res = run_bench(tmp_path, quick=True, log=lambda *a: None)
    contract = {"fis": {"speedup", "max_abs_diff", "skfuzzy_us", "ours_us"},
                "step": {"ratio_to_mj_step", "mj_step_us", "closed_loop_us", "with_logging_us"},
                "montecarlo": {"runs", "sim_seconds_each", "wall_seconds", "env_steps_per_s", "peak_rss_mb"},
                "peer": {"peer_tick_us", "afismc_tick_us", "ratio"}}
    saved = json.loads((tmp_path / "results.json").read_text())
    for part, keys in contract.items():
        assert keys <= set(saved[part]), part
    assert saved["machine"]["cores"] >= 1
    assert saved["fis"]["max_abs_diff"] <= 1e-9
    assert "| FIS-2 speedup" in (tmp_path / "results.md").read_text()
    assert res["montecarlo"]["runs"] == 8
    assert saved["peer"]["ratio"] > 1 and saved["peer"]["max_abs_torque_diff_nm"] <= 1e-6
    robots = {"planar3", "puma560_wrist_welded", "puma560_joints_1_3_welded", "puma560", "menagerie_ur5e"}
    assert robots <= set(saved["robots"])
    for name, row in saved["robots"].items():
        assert row["ratio_to_mj_step"] == pytest.approx(row["closed_loop_us"] / row["mj_step_us"]), name
        assert row["mj_step_us"] > 0 and row["joints"] in (3, 6) and row["replay_matches"], name
    assert any("fuzzy" in k for k in saved["peers"]) and len(saved["peers"]) >= 4
    for name, row in saved["peers"].items():
        assert row.get("skipped") or row["ratio"] == pytest.approx(row["us_per_sim_ms"] / row["afismc_us_per_sim_ms"])
    assert 0 < saved["montecarlo"]["rollout_fraction"] < 1.5
    assert 0 < saved["startup"]["help_s"] < saved["startup"]["first_tick_cold_s"]
    assert sorted(saved["summary"], key=int) == ["100", "1000"]
    assert all(r["summary_seconds"] > 0 and r["added_mb"] >= 0 for r in saved["summary"].values())
    assert "The study summary alone" in (tmp_path / "results.md").read_text()


def test_report_section_pairs_the_draws(tmp_path):
    from pathlib import Path

    from afismc.apps.report import montecarlo_section

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "montecarlo.toml")
    exp = dataclasses.replace(exp, cases=tuple(dataclasses.replace(c, duration_s=0.5) for c in exp.cases))
    lines = montecarlo_section(exp, 4, tmp_path)
    text = "\n".join(lines)
    assert "| AFISMC |" in text and "| ISMC |" in text and "of the 4 draws" in text
    assert (tmp_path / "montecarlo_rms.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_shipped_study_in_full():
    """`make test-slow`: the 1000 x 10 s study; one run picked at random equals its single run."""
    from pathlib import Path

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "montecarlo.toml")
    cases = plan_cases(exp.study)
    res = run_batch(cases)
    assert res.ok.all() and len(cases) == 1000
    k = 137
    single = run_case(cases[k])
    assert res.metrics["rms_rad"][k] == pytest.approx(single.metrics["rms_rad"], rel=1e-9)
    assert np.percentile(res.metrics["rms_rad"], 95) < 10 * np.percentile(res.metrics["rms_rad"], 5)


SWEEP = """
description = "a small sweep"
[sweep]
runs = 2
seed = 3
chunk_runs = 5
[sweep.grid]
controller = ["ismc", "afismc"]
"uncertainty.param_delta" = [0.0, 0.2]
[[sweep.axes]]
name = "reference"
[[sweep.axes.levels]]
label = "ramp"
reference = { kind = "ramp", rate_rad_s = [0.1] }
[[sweep.axes.levels]]
label = "circle"
reference = { kind = "circle", period_s = 2.0 }
start = "at_rest_on_reference"
[defaults]
duration_s = 0.2
[defaults.uncertainty]
param_spread = 0.1
[[cases]]
name = "T"
controller = "ismc"
"""


def test_a_sweep_is_a_grid_of_validated_cells(tmp_path):
    exp = load_experiment(study_file(tmp_path, SWEEP, "sweep.toml"))
    plan = exp.study
    assert plan.kind == "sweep" and len(plan.cells) == 8 and plan.n_runs == 16
    assert [a.name for a in plan.axes] == ["controller", "uncertainty.param_delta", "reference"]
    c = plan.cells[-1]
    assert c.controller == "afismc" and c.uncertainty.param_delta == 0.2 and c.reference.kind == "circle"
    assert c.start == "at_rest_on_reference" and c.uncertainty.param_spread == 0.1      # the template's, kept
    assert plan.labels(15) == {"controller": "afismc", "uncertainty.param_delta": "0.2", "reference": "circle"}
    assert plan.case(1).seed == plan.case(3).seed == mc.run_seed(3, 1)               # paired across cells
    assert [len(r) for r in plan.chunks()] == [5, 5, 5, 1]


DELTA = '"uncertainty.param_delta" = [0.0, 0.2]'


@pytest.mark.parametrize("old, new, message", [
    (DELTA, DELTA, None),
    (DELTA, '"uncertainty.param_dleta" = [0.0]',
     r"sweep cell \[.*uncertainty.param_dleta=0.0.*unknown key 'uncertainty.param_dleta'"),
    (DELTA, '"uncertainty.param_delta" = [0.0, -2.0]', r"uncertainty.param_delta' = -2.0 is out of range"),
    (DELTA, '"uncertainty.param_delta" = []', r"'sweep.grid.uncertainty.param_delta' must be a non-empty list"),
    (DELTA, '"seed" = [1, 2]', r"sweep axis 'seed' sets 'seed'; a study draws each run's seed from sweep.seed"),
    (DELTA, '"rms_rad" = [1, 2]', r"sweep axis 'rms_rad' would be the table column 'rms_rad', which is taken"),
    ('name = "reference"', 'name = "ok"', r"sweep axis 'ok' would be the table column 'ok'"),
    (DELTA, "\n".join(f'"uncertainty.noise_q_rad{i}" = [{", ".join(str(j) for j in range(100))}]'
                      for i in range(10)), r"the sweep's axes make 4e\+20 cells \(2 x 100 x 100 .*at most 20000"),
    (DELTA, f'"uncertainty.param_delta" = [{", ".join(str(i * 1e-6) for i in range(10_001))}]',
     r"sweep axis 'uncertainty.param_delta' has 10001 levels; allowed: at most 10000"),
    ('label = "circle"\nreference = { kind = "circle", period_s = 2.0 }',
     'label = "circle"\nreference = { kind = "circle", period_s = 2.0, radius_m = 2.0 }',
     r"sweep cell \[controller=ismc, uncertainty.param_delta=0.0, reference=circle\]: .*leaves the workspace"),
    ('controller = ["ismc", "afismc"]', 'controller = ["ismc", "lqr"]', r"unknown controller 'lqr'"),
    ('label = "circle"', 'label = "ramp"', r"axis 'reference' has two levels with the same label"),
    ('name = "reference"', 'name = "controller"', r"sweep axis 'controller' is given twice"),
])
def test_bad_sweep_keys_and_values_are_loader_errors(tmp_path, old, new, message):
    text = SWEEP.replace(old, new)
    path = study_file(tmp_path, text, "sweep.toml")
    if message is None:
        load_experiment(path)
        return
    with pytest.raises(ConfigError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)


def test_a_sweep_runs_into_one_table_that_duckdb_reads(tmp_path):
    path = study_file(tmp_path, SWEEP, "sweep.toml")
    r = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "runs")])
    assert r.exit_code == 0, r.output
    out = tmp_path / "runs" / "sweep"
    table = tbl.read(out)
    assert table.num_rows == 16 and table.column("run").to_pylist() == list(range(16))
    for col in ("controller", "controller_label", "uncertainty__param_delta", "uncertainty__param_delta_label",
                "reference", "seed", "link_scales", "rms_rad", "chattering_nm_per_s", "rms_per_joint_rad", "ok",
                "failed_at_s", "rise_time_s"):
        assert col in table.column_names, col
    # a grid axis comes back typed, under a name SQL takes unquoted, its label beside it
    assert table.schema.field("uncertainty__param_delta").type == pa.float64()
    assert table.column("uncertainty__param_delta").to_pylist()[:8] == [0.0] * 4 + [0.2] * 4
    assert table.column("uncertainty__param_delta_label").to_pylist()[:8] == ["0.0"] * 4 + ["0.2"] * 4
    n = duckdb.sql(f"select count(*) from '{out}/table/*.parquet' where uncertainty__param_delta > 0.1").fetchall()
    assert n == [(8,)]
    columns = json.loads((out / "study.json").read_text())["columns"]
    assert columns["uncertainty.param_delta"] == {"column": "uncertainty__param_delta", "type": "double",
                                                  "label_column": "uncertainty__param_delta_label"}
    assert columns["reference"] == {"column": "reference", "type": "string", "label_column": "reference"}
    assert (out / "histogram.png").stat().st_size > 10_000
    meta = json.loads(pq.read_schema(sorted((out / "table").glob("*.parquet"))[0]).metadata[b"afismc.studies.study"])
    assert meta["experiment"] == "sweep" and meta["plan"]["runs"] == 2 and "mujoco_version" in meta["provenance"]
    p95 = duckdb.sql(f"select controller, quantile_cont(rms_rad, 0.95) as p95 from '{out}/table/*.parquet' "
                     "group by controller order by controller").fetchall()
    assert [row[0] for row in p95] == ["afismc", "ismc"] and all(row[1] > 0 for row in p95)
    readme = readme_duckdb_example().replace("runs/claims/table", f"{out}/table").replace(".show()", ".fetchall()")
    ns: dict = {}
    exec(compile(readme.replace("duckdb.sql(", "rows = duckdb.sql(", 1), "README.md", "exec"), ns)
    assert len(ns["rows"]) == 4 and all(r[2] > 0 and r[3] >= 0 for r in ns["rows"])     # 2 controllers x 2 references
    typed = readme_duckdb_example("runs/mysweep/table").replace("runs/mysweep/table", f"{out}/table")
    ns = {}
    exec(compile(typed, "README.md", "exec"), ns)                   # the pandas example, as written
    assert list(ns["df"]["delta"]) == [0.2, 0.2] and set(ns["df"]["controller"]) == {"ismc", "afismc"}
    # row 13 is the single run of its cell with its seed
    exp = load_experiment(path)
    single = run_case(exp.study.case(13))
    assert table.column("rms_rad")[13].as_py() == pytest.approx(single.metrics["rms_rad"], rel=1e-12)
    s = json.loads((out / "summary.json").read_text())
    assert s["study"]["kind"] == "sweep" and len(s["cells"]) == 8 and s["study"]["runs"] == 16


_KILL = r"""
import os, signal, sys
sys.path.insert(0, {root!r})
from pathlib import Path
from afismc.studies import study, table
from afismc.experiment import load_experiment
written = table.write_chunk
def write_then_maybe_die(t, path):
    written(t, path)
    if path.name == "chunk-{kill:06d}.parquet":
        os.kill(os.getpid(), signal.SIGKILL)
table.write_chunk = write_then_maybe_die
exp = load_experiment({path!r})
study.run_study(exp.study, Path({out!r}))
"""


@pytest.mark.parametrize("kill", [0, pytest.param(2, marks=pytest.mark.slow)], ids=["first-chunk", "third-chunk"])
def test_a_killed_study_resumes_to_the_same_table(tmp_path, kill):
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parent.parent)
    path = study_file(tmp_path, SWEEP, "sweep.toml")
    proc = subprocess.run([sys.executable, "-c", _KILL.format(root=root, kill=kill, path=str(path),
                                                              out=str(tmp_path / "killed"))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr[-2000:]
    out = tmp_path / "killed" / "sweep"
    assert not (out / "summary.json").exists()                # nothing claims the study is complete
    assert len(list((out / "table").glob("chunk-*.parquet"))) == kill + 1
    exp = load_experiment(path)
    summary = mc.run_study(exp.study, tmp_path / "killed")
    assert summary["study"]["chunks_resumed"] == kill + 1 and summary["study"]["chunks_run"] == 3 - kill
    whole = mc.run_study(exp.study, tmp_path / "whole")
    assert whole["study"]["chunks_resumed"] == 0
    assert tbl.read(out).drop(["error"]).equals(tbl.read(tmp_path / "whole" / "sweep").drop(["error"]))


def test_a_changed_config_refuses_to_resume(tmp_path):
    path = study_file(tmp_path, SWEEP, "sweep.toml")
    mc.run_study(load_experiment(path).study, tmp_path / "runs")
    changed = study_file(tmp_path, SWEEP.replace("duration_s = 0.2", "duration_s = 0.3"), "sweep.toml")
    with pytest.raises(ConfigError, match=r"another config, which this one does not extend .*duration_s: 0.2 -> 0.3"
                                          r".*--fresh"):
        mc.run_study(load_experiment(changed).study, tmp_path / "runs")
    again = mc.run_study(load_experiment(changed).study, tmp_path / "runs", fresh=True)
    assert again["study"]["chunks_resumed"] == 0
    reseeded = study_file(tmp_path, SWEEP.replace("duration_s = 0.2", "duration_s = 0.3")
                          .replace("seed = 3", "seed = 4"), "sweep.toml")
    with pytest.raises(ConfigError, match=r"differs in \d+ place\(s\), first seed: 3 -> 4"):   # the key changed, first
        mc.run_study(load_experiment(reseeded).study, tmp_path / "runs")


@pytest.mark.parametrize("old, new", [("runs = 2", "runs = 5"),
                                      ('"uncertainty.param_delta" = [0.0, 0.2]',
                                       '"uncertainty.param_delta" = [0.0, 0.2, 0.4]')],
                         ids=["more seeds", "more levels"])
def test_a_study_grows_into_more_seeds_or_levels(tmp_path, old, new):
    """More seeds or more levels add the missing runs; the grown table equals a fresh one of the
    larger plan, every column bit for bit, and the runs it kept were not run again."""
    small = load_experiment(study_file(tmp_path, SWEEP, "sweep.toml")).study
    mc.run_study(small, tmp_path / "runs")
    big = load_experiment(study_file(tmp_path, SWEEP.replace(old, new), "big.toml")).study
    grown_plan = dataclasses.replace(big, experiment=small.experiment)
    s = mc.run_study(grown_plan, tmp_path / "runs")
    assert s["study"]["runs_resumed"] == small.n_runs and s["study"]["chunks_resumed"] == len(small.chunks())
    mc.run_study(big, tmp_path / "fresh")
    a, b = tbl.read(tmp_path / "runs" / "sweep"), tbl.read(tmp_path / "fresh" / "big")
    assert a.schema.equals(b.schema, check_metadata=False) and a.num_rows == big.n_runs
    for col in a.column_names:
        assert a.column(col).to_pylist() == b.column(col).to_pylist(), col
    assert not (tmp_path / "runs" / "sweep" / ".table.grow").exists()
    # a stray chunk is refused by name, not counted
    stray = tmp_path / "runs" / "sweep" / "table" / "chunk-000099.parquet"
    stray.write_bytes((tmp_path / "fresh" / "big" / "table" / "chunk-000000.parquet").read_bytes())
    with pytest.raises(ConfigError, match="chunk-000099.parquet: not a chunk of this study"):
        mc.run_study(grown_plan, tmp_path / "runs")
    # a growth cut off before or after its manifest is written is undone or completed on the next start
    stray.unlink()
    original = tbl.write_manifest
    for after in (False, True):
        bigger = dataclasses.replace(grown_plan, runs=grown_plan.runs + 1 + after)

        def cut(out, plan, after=after):
            if after:
                original(out, plan)
            raise KeyboardInterrupt
        tbl.write_manifest = cut
        try:
            with pytest.raises(KeyboardInterrupt):
                mc.run_study(bigger, tmp_path / "runs")
        finally:
            tbl.write_manifest = original
        assert (tmp_path / "runs" / "sweep" / ".table.grow" / "READY").exists()
        s = mc.run_study(bigger, tmp_path / "runs")
        assert s["study"]["runs"] == bigger.n_runs and s["study"]["runs_resumed"] == grown_plan.n_runs
        grown_plan = bigger
    assert not (tmp_path / "runs" / "sweep" / ".table.grow").exists()


def test_progress_lines_without_a_terminal(tmp_path, monkeypatch):
    """With stdout redirected (a CI log, nohup, a notebook) run, montecarlo and tune still report:
    plain lines on stderr with done / total, the rate and the time left."""
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    monkeypatch.setenv("AFISMC_PROGRESS_EVERY_S", "0")
    path = study_file(tmp_path)
    src = (root / "experiments" / "puma560_compare.toml").read_text()
    (tmp_path / "cmp.toml").write_text(
        src.replace('cases = ["PID", "FOPID", "Fuzzy-PID", "FO-Fuzzy-PID", "ISMC", "AFISMC"]', 'cases = ["PID"]')
        .replace("duration_s = 3.0", "duration_s = 0.2"))
    for args, unit in ((["montecarlo", str(path), "--runs", "3"], "runs"), (["run", str(path), "--no-logs"], "runs"),
                       (["run", str(root / "experiments" / "ramp.toml"), "--no-logs", "--no-plots"], "ticks"),
                       (["tune", str(tmp_path / "cmp.toml"), "--budget", "2"], "trials")):
        r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "out")])    # (in process: 4 fewer starts)
        assert r.exit_code == 0, (args, r.output[-2000:])
        lines = [x for x in r.stderr.splitlines() if f" {unit}/s, " in x]
        assert lines and ("left" in lines[-1]) and "(100 %)" in lines[-1], (args, r.stderr[-2000:])


@pytest.fixture()
def small_study(tmp_path):
    path = study_file(tmp_path)
    out = tmp_path / "runs"
    r = CliRunner().invoke(main, ["montecarlo", str(path), "--runs", "4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    return out / "study"


def test_every_bit_flip_in_a_chunks_pages_is_refused_or_harmless(small_study, tmp_path):
    """Page checksums: a flipped bit in a chunk is refused naming the file, or leaves the rows as
    they were (a bit of padding or of an unread statistic); never a different metric."""
    import random

    chunk = sorted((small_study / "table").glob("chunk-*.parquet"))[0]
    good = tbl.read_chunk(chunk)
    data = chunk.read_bytes()
    rng = random.Random(2)
    refused = 0
    for trial in range(80):
        bad = bytearray(data)
        bad[rng.randrange(4, len(bad) - 8)] ^= 1 << rng.randrange(8)     # not the magic bytes
        copy = tmp_path / f"flip{trial}.parquet"
        copy.write_bytes(bytes(bad))
        try:
            rows = tbl.read_chunk(copy)
        except ConfigError as exc:
            assert str(copy) in str(exc) and "damaged study chunk" in str(exc)
            refused += 1
            continue
        assert rows.equals(good), f"flip {trial} changed the rows unnoticed"
    assert refused > 40


@pytest.mark.parametrize("content", [b"", b"PAR1", b"\xff\xfe garbage"])
def test_a_cut_or_empty_chunk_is_an_error_naming_it(small_study, content):
    chunk = sorted((small_study / "table").glob("chunk-*.parquet"))[0]
    chunk.write_bytes(content)
    with pytest.raises(ConfigError, match=str(chunk)):
        tbl.read(small_study)


@pytest.mark.parametrize("content", [b"", b'{"fingerprint": "ab', b"\xff\xfe", b"[]"])
def test_a_damaged_manifest_is_an_error_naming_it(small_study, content):
    (small_study / "study.json").write_bytes(content)
    with pytest.raises(ConfigError, match=str(small_study / "study.json")):
        tbl.read(small_study)


def test_a_chunk_of_another_study_is_refused_on_read(small_study, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    path = study_file(other, STUDY.replace("seed = 4", "seed = 5"))
    r = CliRunner().invoke(main, ["montecarlo", str(path), "--runs", "4", "--out", str(other / "runs")])
    assert r.exit_code == 0, r.output
    foreign = sorted((other / "runs" / "study" / "table").glob("chunk-*.parquet"))[0]
    (small_study / "table" / "chunk-000099.parquet").write_bytes(foreign.read_bytes())
    with pytest.raises(ConfigError, match="chunk-000099.parquet: not a chunk of the study"):
        tbl.read(small_study)


def test_view_refuses_an_edited_manifest_before_it_simulates(small_study):
    from afismc.apps.viewer import prepare

    man = json.loads((small_study / "study.json").read_text())
    man["plan"]["cells"][0]["duration_s"] = 0.9                    # one edited value
    (small_study / "study.json").write_text(json.dumps(man))
    with pytest.raises(ConfigError, match="its plan does not give its fingerprint"):
        prepare(small_study, ["0"], small_study / "view")


@pytest.mark.parametrize("refingerprint", [False, True], ids=["edited", "edited-and-rehashed"])
def test_view_imports_no_law_a_planted_manifest_names(small_study, tmp_path, monkeypatch, refingerprint):
    """A shared study folder whose study.json names evil.py: refused before evil.py is imported,
    whether the edit left the fingerprint stale or recomputed it (a relative law path is refused)."""
    from afismc.apps.viewer import prepare
    from afismc.studies.sweep import data_fingerprint

    marker = tmp_path / "ran"
    (tmp_path / "evil.py").write_text(f"open({str(marker)!r}, 'w').write('x')\nclass L:\n    pass\n")
    monkeypatch.chdir(tmp_path)
    man = json.loads((small_study / "study.json").read_text())
    man["plan"]["cells"][0]["controller"] = "evil.py:L"
    if refingerprint:
        man["fingerprint"] = data_fingerprint(man["plan"])
    (small_study / "study.json").write_text(json.dumps(man))
    with pytest.raises(ConfigError, match="relative path" if refingerprint else "does not give its fingerprint"):
        prepare(small_study, ["0"], small_study / "view")
    assert not marker.exists()


def test_a_large_sweep_loads_without_building_a_plant_per_cell(tmp_path):
    """2,000 cells that differ in their gains load in a few seconds: one cell per kind is built whole."""
    import time

    gains = ", ".join(str(10.0 + i) for i in range(1000))
    text = SWEEP.replace(DELTA, f'"controller_params.gamma_nm" = [{gains}]').replace(
        'controller = ["ismc", "afismc"]', 'controller = ["ismc"]')
    t0 = time.perf_counter()
    exp = load_experiment(study_file(tmp_path, text, "big.toml"))
    assert len(exp.study.cells) == 2000
    assert time.perf_counter() - t0 < 8.0


def test_a_cell_whose_every_run_diverged_is_in_the_printed_table(tmp_path):
    text = SWEEP.replace(DELTA, '"uncertainty.param_delta" = [0.0]').replace(
        'controller = ["ismc", "afismc"]', 'controller = ["ismc"]\n"plant.max_joint_speed_rad_s" = [100.0, 0.01]')
    r = CliRunner().invoke(main, ["run", str(study_file(tmp_path, text, "wild.toml")), "--out", str(tmp_path / "r")])
    assert "every one of its 2 runs diverged" in r.output, r.output
    assert "plant.max_joint_speed_rad_s=0.01" in r.output


def test_a_table_written_before_a_metric_was_added_still_reads_resumes_and_grows(tmp_path):
    """A chunk an older version wrote lacks a metric added since: it is read with the columns it has
    (the new metric null in its rows), the study resumes and grows around it, and study.json says
    which version wrote each chunk."""
    text = STUDY.replace("runs = 6", "runs = 4\nchunk_runs = 2")
    exp = load_experiment(study_file(tmp_path, text))
    out = tmp_path / "runs" / "study"
    mc.run_study(exp.study, tmp_path / "runs")
    first = tbl.chunk_path(out / "table", 0)
    old = pq.read_table(first)
    meta = json.loads(old.schema.metadata[b"afismc.studies.study"])
    meta["provenance"] = dict(meta["provenance"], afismc_version="0.0.9", git_commit="old")
    dropped = "itae_rad_s2"
    assert dropped in old.column_names
    older = old.drop_columns([dropped]).replace_schema_metadata({b"afismc.studies.study": json.dumps(meta)})
    pq.write_table(older, first, write_page_checksum=True)
    table = tbl.read(out)
    assert table.column_names == tbl.read(out).column_names and dropped in table.column_names
    values = table.column(dropped).to_pylist()
    assert values[:2] == [None, None] and all(v is not None for v in values[2:])
    assert tbl.read(out, [dropped, "rms_rad"]).column(dropped).to_pylist()[:2] == [None, None]
    # resume (nothing to do) and growth (4 -> 6 runs) across the versions
    s = mc.run_study(exp.study, tmp_path / "runs")
    assert s["study"]["runs_resumed"] == 4
    man = json.loads((out / "study.json").read_text())
    assert man["chunks"]["chunk-000000.parquet"]["afismc_version"] == "0.0.9"
    assert man["chunks"]["chunk-000001.parquet"]["afismc_version"] != "0.0.9"
    bigger = dataclasses.replace(exp.study, runs=6)
    s = mc.run_study(bigger, tmp_path / "runs")
    assert s["study"]["runs_resumed"] == 4 and s["study"]["runs"] == 6
    grown = tbl.read(out)
    assert grown.num_rows == 6 and grown.column(dropped).to_pylist()[:2] == [None, None]
    assert json.loads((out / "study.json").read_text())["chunks"]["chunk-000000.parquet"]["git_commit"] == "old"
    # real damage is still damage: a core column missing
    pq.write_table(pq.read_table(first).drop_columns(["ok"]), first, write_page_checksum=True)
    with pytest.raises(ConfigError, match="column 'ok' missing"):
        tbl.read(out)


def test_a_table_written_before_a_config_key_was_added_resumes(tmp_path):
    """A study made by a version whose cells lacked a key added since (here: the loop's actuator and
    sensor tables) resumes into the same table, its rows kept, instead of 'another config'."""
    from afismc.studies.sweep import data_fingerprint

    exp = load_experiment(study_file(tmp_path, SWEEP, "sweep.toml"))
    mc.run_study(exp.study, tmp_path / "runs")
    out = tmp_path / "runs" / "sweep"
    before = tbl.read(out)
    man = json.loads((out / "study.json").read_text())
    for cell in man["plan"]["cells"]:
        cell.pop("actuator"), cell.pop("sensor")                   # as the older version wrote them
    old_fp = data_fingerprint(man["plan"])
    man["fingerprint"] = old_fp
    (out / "study.json").write_text(json.dumps(man))
    for f in (out / "table").glob("chunk-*.parquet"):
        t = pq.read_table(f)
        meta = json.loads(t.schema.metadata[b"afismc.studies.study"])
        meta["fingerprint"] = old_fp
        pq.write_table(t.replace_schema_metadata({b"afismc.studies.study": json.dumps(meta)}), f,
                       write_page_checksum=True)
    s = mc.run_study(exp.study, tmp_path / "runs")
    assert s["study"]["runs_resumed"] == exp.study.n_runs and s["study"]["chunks_run"] == 0
    after = tbl.read(out)
    assert after.column("rms_rad").to_pylist() == before.column("rms_rad").to_pylist()
    assert json.loads((out / "study.json").read_text())["fingerprint"] == exp.study.fingerprint()


@pytest.mark.parametrize("grid, named", [("uncertainty.param_delta", "uncertainty__param_delta"),
                                         ("uncertainty.param_delta", "uncertainty__param_delta_label"),
                                         ("controller", "controller_label")])
def test_two_axes_that_would_be_one_column_are_refused_at_load(tmp_path, grid, named):
    """Issue 30, item 7: a grid axis and a named axis that make the same table column were a table
    no read could split ("a damaged chunk ... remove it", for ever); now refused naming both."""
    import tomllib

    from afismc.experiment import experiment_from_data

    values = '["ismc", "afismc"]' if grid == "controller" else "[0.0, 0.1]"
    text = f'''
[sweep]
runs = 1
[sweep.grid]
"{grid}" = {values}
[[sweep.axes]]
name = "{named}"
[[sweep.axes.levels]]
label = "a"
[defaults]
duration_s = 0.05
[[cases]]
name = "c"
controller = "ismc"
'''
    with pytest.raises(ConfigError, match=f"sweep axes '{grid}' and '{named}' would both be the table column"):
        experiment_from_data(tomllib.loads(text), tmp_path / "x.toml", text)


@pytest.mark.slow   # (make test-long: 19 s of loading the realism study in a fresh process)
def test_loading_a_big_study_leaves_the_process_able_to_fork():
    """Loading experiments/realism.toml checks 2,305 cases by building them; with glibc's moving mmap
    threshold their freed MuJoCo arenas stayed reserved (59 GB of address space) and every later
    fork failed with ENOMEM (Ray's start, a test's subprocess).  In a fresh process, as the command
    line runs (afismc.apps.cli.return_freed_memory)."""
    import subprocess
    import sys

    code = ("from pathlib import Path; import subprocess; from afismc.apps.cli import return_freed_memory; "
            "return_freed_memory(); from afismc.experiment import load_experiment; "
            "load_experiment(Path('experiments/realism.toml')); "
            "s = open('/proc/self/status').read(); print(int(s.split('VmData:')[1].split()[0]) // 1024); "
            "subprocess.run(['true'], preexec_fn=lambda: None, check=True)")
    from pathlib import Path

    r = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parent.parent,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert int(r.stdout.split()[-1]) < 8 * 1024                  # MB of address space reserved


def test_a_reader_during_a_growth_sees_the_old_study_or_the_grown_one(tmp_path, monkeypatch):
    """While a study grows (the manifest rewritten, the old table swapped out and the new one in:
    a gap made 50 ms wide here), a reader in another thread reads whole tables only, old or
    grown (before the table lock it read "no study table" or "not a chunk of the study")."""
    import threading
    import time

    small = load_experiment(study_file(tmp_path, SWEEP, "sweep.toml")).study
    mc.run_study(small, tmp_path / "runs")
    big = load_experiment(study_file(tmp_path, SWEEP.replace("runs = 2", "runs = 5"), "big.toml")).study
    grown_plan = dataclasses.replace(big, experiment=small.experiment)
    out = tmp_path / "runs" / "sweep"
    real_replace = tbl.os.replace

    def slow_replace(a, b):                       # the swap's two renames, 50 ms apart
        real_replace(a, b)
        time.sleep(0.05)

    monkeypatch.setattr(tbl.os, "replace", slow_replace)
    seen, errors, done = set(), [], threading.Event()

    def reader():
        while not done.is_set():
            try:
                seen.add(tbl.read(out, ["run"]).num_rows)
            except Exception as exc:            # noqa: BLE001 (what a reader would have seen)
                errors.append(f"{type(exc).__name__}: {exc}")

    t = threading.Thread(target=reader)
    t.start()
    try:
        mc.run_study(grown_plan, tmp_path / "runs")
    finally:
        done.set()
        t.join()
    assert not errors, errors[:3]
    assert seen <= {small.n_runs, grown_plan.n_runs} | set(range(small.n_runs, grown_plan.n_runs + 1))
    assert tbl.read(out).num_rows == grown_plan.n_runs


def test_a_large_studys_summary_reads_its_numeric_columns_alone():
    """Beyond SUMMARY_RUNS_MAX runs the summary reads ok, cell and the metrics only (no per-joint
    lists): it is computed from a table holding nothing else, 20,000 runs drawn here, with the
    percentiles numpy gives on the same columns; memory per run is then 8 bytes a metric (Arrow
    columns into numpy, no Python objects; the whole table as Python lists was 2.4 KB a run)."""
    exp = load_experiment(ROOT / "experiments" / "montecarlo.toml")
    plan = dataclasses.replace(exp.study, runs=20_000)
    cols = mc.summary_columns(plan)
    assert cols == ["ok", "cell", *mc.RUN_METRICS]
    rng = np.random.default_rng(5)
    n = plan.runs
    data = {"ok": rng.random(n) > 0.01, "cell": np.zeros(n, dtype=np.int64)}
    data |= {k: rng.lognormal(-8, 1, n) for k in mc.RUN_METRICS}
    data["rms_rad"][:7] = np.nan
    table = pa.table({k: pa.array(v, mask=np.isnan(v) if v.dtype == float else None) for k, v in data.items()})
    s = mc.summarize(plan, table, {"wall_seconds": 1.0, "chunks": 1, "chunks_run": 1})
    good = data["ok"] & np.isfinite(data["rms_rad"])
    assert s["percentiles"]["rms_rad"]["p50"] == float(np.percentile(data["rms_rad"][good], 50))
    assert s["study"]["failed"] == int((~data["ok"]).sum()) and "runs" not in s
    small = dataclasses.replace(exp.study, runs=mc.SUMMARY_RUNS_MAX)
    assert mc.summary_columns(small)[-5:] == ["run", "seed", "failed_at_s", "link_scales", "rms_per_joint_rad"]
