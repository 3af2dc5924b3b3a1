"""Experiment files: loading (every error names the file and the key) and the summary.json contract."""

import json
import textwrap

import pytest

from afismc.errors import ConfigError
from afismc.experiment import load_experiment, run_experiment


def write(tmp_path, text, name="x.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


BASE = """
[defaults]
duration_s = 0.2
[[cases]]
name = "A"
controller = "ismc"
"""


def test_loads_minimal(tmp_path):
    exp = load_experiment(write(tmp_path, BASE))
    assert exp.name == "x" and exp.cases[0].controller_params.gamma_nm == (20.0,)


@pytest.mark.parametrize("snippet, message", [
    ("duration_sec = 1.0", r"unknown key 'duration_sec'; allowed keys here: .*duration_s"),
    ("duration_s = 'long'", r"key 'duration_s' = 'long' must be a number"),
    ("duration_s = -1.0", r"key 'duration_s' = -1.0 is out of range; allowed: > 0.0"),
    ("belief = 'exact'",
     r"key 'belief' = 'exact' is not allowed for model 'planar3'; allowed: 'mujoco', 'corrected', 'as_printed'"),
    ("[cases.controller_params]\ngama_nm = 3.0", r"unknown key 'controller_params.gama_nm'"),
    ("[cases.controller_params]\ngamma_nm = -3.0", r"controller_params.gamma_nm\[0\]' = -3.0 is out of range"),
    ("[cases.plant]\nintegrator = 'rk4'", r"'plant.integrator' = 'rk4' is not allowed; allowed: 'RK4'"),
    ("[cases.reference]\nkind = 'spiral'", r"'reference.kind' = 'spiral' is not allowed; allowed: 'ramp'"),
    ("[cases.reference]\nkind = 'sine'\nrate_rad_s = 1.0", r"unknown key 'reference.rate_rad_s'"),
    ("[cases.uncertainty]\nparam_delta = 'x'", r"'uncertainty.param_delta' = 'x' must be a number"),
    ("[cases.thesis]\nrms = 1.0", r"'thesis.rms' is not a metric; allowed: .*rms_rad"),
    ("control_period_s = 0.0015", r"control_period_s = 0.0015 is not an integer multiple"),
    ("[cases.reference]\nkind = 'line'\nend_m = [0.9, 0.0]\nmove_time_s = 0.1",
     r"leaves the workspace: .*reachable radius"),
])
def test_bad_input_names_file_and_key(tmp_path, snippet, message):
    text = BASE + snippet + "\n"
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)


def test_unknown_controller_in_file(tmp_path):
    path = write(tmp_path, BASE.replace('"ismc"', '"lqr"'))
    with pytest.raises(ConfigError, match=r"x.toml.*unknown controller 'lqr'; known: afismc, ctc, fo_fuzzy_pid, "
                                          r"fopid, fuzzy_pid, ismc, pid, smc"):
        load_experiment(path)


def test_top_level_unknown_key(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown key 'case'"):
        load_experiment(write(tmp_path, BASE + "\n[case]\nx = 1\n".replace("[case]", "[case]")))


def test_missing_file_lists_known(tmp_path):
    write(tmp_path, BASE, "known.toml")
    with pytest.raises(ConfigError, match="known in .*: known"):
        load_experiment(tmp_path / "nope.toml")


def test_afismc_inherits_ismc_defaults(tmp_path):
    exp = load_experiment(write(tmp_path, """
    [defaults.controller_params.ismc]
    gamma_nm = 7.0
    [defaults.controller_params.afismc]
    spread_kp = 0.3
    [[cases]]
    name = "I"
    controller = "ismc"
    [[cases]]
    name = "A"
    controller = "afismc"
    """))
    i, a = exp.cases
    assert i.controller_params.gamma_nm == a.controller_params.gamma_nm == (7.0,)
    assert a.controller_params.spread_kp == 0.3


def test_summary_contract(tmp_path):
    path = write(tmp_path, BASE + '\n[[cases]]\nname = "B%"\ncontroller = "ctc"\n[cases.thesis]\nrms_rad = 0.001\n')
    results, summary = run_experiment(load_experiment(path), tmp_path / "runs", plots=True)
    on_disk = json.loads((tmp_path / "runs" / "x" / "summary.json").read_text())
    assert on_disk["experiment"] == "x"
    for c in on_disk["cases"]:
        assert {"name", "controller", "belief", "uncertainty", "metrics", "thesis", "files"} <= set(c)
        assert {"rms_rad", "max_abs_error_rad"} <= set(c["metrics"])
        assert {"mcap", "rrd", "plots"} <= set(c["files"])
        for p in c["files"]["plots"]:
            assert (tmp_path / "runs" / "x").exists() and open(p, "rb").read(4) == b"\x89PNG"
    assert on_disk["cases"][0]["thesis"] is None
    assert on_disk["cases"][1]["thesis"] == {"rms_rad": 0.001}


def test_a_run_that_saturates_is_marked_saturated_not_ok(tmp_path):
    """A case at its torque limits 92 % of the time ran (no divergence) but is not plain "ok": the
    summary's status, the printed table and a study's summary say "saturated"."""
    from afismc.apps.console import results_table
    from afismc.sim.metrics import SATURATED_FRACTION, run_status

    path = tmp_path / "sat.toml"
    path.write_text(textwrap.dedent('''
        [defaults]
        duration_s = 0.3
        [defaults.reference]
        kind = "step"
        height_rad = [1.5]
        [[cases]]
        name = "big"
        controller = "ismc"
        [[cases]]
        name = "small"
        controller = "ismc"
        reference = { kind = "step", height_rad = [0.01] }
        '''))
    results, summary = run_experiment(load_experiment(path), tmp_path / "runs", logs=False, plots=False)
    by = {c["name"]: c for c in summary["cases"]}
    assert by["big"]["metrics"]["saturation_fraction"] > SATURATED_FRACTION and by["big"]["status"] == "saturated"
    assert by["big"]["ok"] and by["small"]["status"] == "ok"
    from rich.console import Console

    rec = Console(record=True, width=250)
    rec.print(results_table("t", summary))
    assert "SATURATED" in rec.export_text()
    assert run_status(False, 0.0) == "failed" and run_status(True, None) == "ok"


def test_a_study_summary_counts_saturated_runs(tmp_path):
    from afismc.studies.study import run_study

    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent('''
        [sweep]
        runs = 1
        [sweep.grid]
        "reference.height_rad" = [[0.01], [1.5]]
        [defaults]
        duration_s = 0.3
        [defaults.reference]
        kind = "step"
        [[cases]]
        name = "s"
        controller = "ismc"
        '''))
    exp = load_experiment(path)
    summary = run_study(exp.study, tmp_path / "runs")
    assert summary["study"]["saturated"] == 1 and [c["saturated"] for c in summary["cells"]] == [0, 1]


def test_the_plain_progress_rate_is_the_current_cases_recent_one(monkeypatch, capsys):
    """Without a terminal the progress line's rate is measured over the current case's last
    10 s: a second case at 1,000 ticks/s after a slow first one reads 1,000/s (it read the
    average since the command started, slower with each case)."""
    from afismc.apps import console

    clock = {"t": 100.0}
    monkeypatch.setattr(console.time, "monotonic", lambda: clock["t"])
    monkeypatch.setenv("AFISMC_PROGRESS_EVERY_S", "0")
    monkeypatch.setattr(type(console.console), "is_terminal", property(lambda self: False))
    with console.progress_bar("ticks", 10_000, "[1/2] slow") as update:
        for k in range(1, 11):
            clock["t"] += 10.0                      # the first case: 100 ticks/s
            update(k * 1000)
        update(0, description="[2/2] fast")
        for k in range(1, 6):
            clock["t"] += 1.0                       # the second: 1,000 ticks/s
            update(k * 1000)
        for k in range(6, 31):
            clock["t"] += 2.0                       # then 500 ticks/s, for longer than the window
            update(5000 + (k - 5) * 1000)
    lines = capsys.readouterr().err.splitlines()
    assert "[1/2] slow: 10000/10000 ticks (100 %), 100 ticks/s" in lines[9]
    assert "[2/2] fast: 5000/10000 ticks (50 %), 1e+03 ticks/s, 5 s left" in lines[15], lines[15]
    assert ", 500 ticks/s" in lines[-1], lines[-1]


@pytest.mark.quick
def test_the_closing_line_names_only_the_files_written(tmp_path):
    """``afismc run`` says which per-case files it wrote: no plots with --no-plots, no logs with
    --no-logs (it said "data/plots" whatever the flags)."""
    from click.testing import CliRunner

    from afismc.apps.cli import main

    exp = tmp_path / "short.toml"
    exp.write_text('description = "d"\n[defaults]\nduration_s = 0.05\n[[cases]]\nname = "a"\ncontroller = "ismc"\n')
    said = {}
    for flags in (("--no-plots", "--no-logs"), ("--no-plots",)):
        r = CliRunner().invoke(main, ["run", str(exp), "--out", str(tmp_path / "runs"), *flags])
        assert r.exit_code == 0, r.output
        said[flags] = " ".join(r.output.split())
    assert "per-case data in" in said[("--no-plots", "--no-logs")]
    assert "per-case data/.mcap/.rrd in" in said[("--no-plots",)]
    assert not list((tmp_path / "runs" / "short").glob("*.png"))
