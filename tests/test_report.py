"""`make report` on small inputs: every section of reports/thesis.md runs and writes its lines, with
every experiment's runs cut to a few ticks (the numbers are meaningless; the code paths are the
report's own).  A section that raises (as the mechanism section once did, calling a loop's string)
fails here.  Slow (half an hour on 2 cores: the studies keep every cell, 15,380 + 9,344 runs of the
readings studies alone), so behind its own marker: `make test-report`."""

from __future__ import annotations

import dataclasses
import json

import pytest

from afismc.apps import report, report_claims
from afismc.experiment import experiment_from_data, load_experiment

SHORT_S = 0.02


def _short_case(c):
    return dataclasses.replace(c, duration_s=SHORT_S)


def _short(exp):
    cases = tuple(_short_case(c) for c in exp.cases)
    study = exp.study
    if study is not None:
        study = dataclasses.replace(study, cells=tuple(_short_case(c) for c in study.cells), runs=1)
    tuning = exp.tuning and dataclasses.replace(exp.tuning, budget=2, duration_s=SHORT_S)
    return dataclasses.replace(exp, cases=cases, study=study, tuning=tuning)


@pytest.mark.report_sections
def test_every_report_section_runs_on_small_inputs(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "load_experiment", lambda p: _short(load_experiment(p)))
    monkeypatch.setattr(report, "experiment_from_data", lambda *a, **k: _short(experiment_from_data(*a, **k)))
    monkeypatch.setattr(report_claims, "load_experiment", lambda p: _short(load_experiment(p)))
    monkeypatch.setattr(report, "MC_RUNS", 4)
    for cell in ("MECHANISM_CELL", "NOISE_CELL"):
        monkeypatch.setitem(getattr(report_claims, cell), "duration_s", SHORT_S)
    out = tmp_path / "reports"
    path = report.write_report(runs_dir=tmp_path / "runs", out_dir=out)
    text = path.read_text()
    for heading in ("## Table 4.1", "## Why AFISMC chattered", "## Robustness"):
        assert heading in text, heading
    assert text.count("\n## ") >= 10
    inputs = json.loads((out / report.INPUTS_FILE).read_text())["inputs"]
    assert "afismc/apps/report.py" in inputs and "experiments/claims.toml" in inputs
    assert report.check_report(out) == []


def test_the_report_check_names_what_changed(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    out.mkdir()
    assert "missing" in report.check_report(out)[0]
    inputs = report.report_inputs()
    (out / report.INPUTS_FILE).write_text(json.dumps({"inputs": inputs}))
    assert report.check_report(out) == []
    edited = dict(inputs, **{"afismc/plots.py": "0" * 64})
    del edited["experiments/ramp.toml"]
    (out / report.INPUTS_FILE).write_text(json.dumps({"inputs": edited | {"models/gone.xml": "1" * 64}}))
    assert report.check_report(out) == ["afismc/plots.py (edited)", "experiments/ramp.toml (new)",
                                        "models/gone.xml (removed)"]


def _row(name, rms, sat=0.0, ok=True, **step):
    from types import SimpleNamespace
    return SimpleNamespace(case=SimpleNamespace(name=name), ok=ok,
                           metrics={"rms_rad": rms, "saturation_fraction": sat, **step})


def test_table_4_1_orderings_against_a_baseline_apply_the_tie_band_floor_and_saturation_rule():
    rows = {}
    for sfx, (a, b, sat) in {"": (2e-4, 3e-4, 0.0), "+20%": (3e-4, 3.01e-4, 0.0),
                             " (as printed)": (4e-4, 2e-4, 0.0), "+20% (as printed)": (1e-4, 2e-4, 0.06)}.items():
        rows[f"X{sfx}"] = _row(f"X{sfx}", a)
        rows[f"Y{sfx}"] = _row(f"Y{sfx}", b, sat)
    got = report.orderings(rows, ("X", "Y"))
    assert [o for _, o, _ in got] == ["win", "tie", "loss", "no verdict"]
    assert "Y+20% (as printed) saturated" in got[3][2]
    rows["X"] = _row("X", 2e-6)
    rows["Y"] = _row("Y", 9e-6)
    assert report.orderings(rows, ("X", "Y"))[0][1] == "tie"        # both below the resolution floor
    assert report._wtl(["win", "tie", "no verdict"]) == "1 / 1 / 0 (1 no verdict)"


def test_fig_4_24_outcomes_per_joint_skip_missing_and_have_no_floor():
    m = {"rise_time_s": [0.1, None], "settling_time_s": [0.2, 0.3], "undershoot_pct": [1e-7, 5.0]}
    n = {"rise_time_s": [0.2, 0.1], "settling_time_s": [0.2, 0.2], "undershoot_pct": [2e-7, 5.01]}
    rows = {"A": _row("A", 0.0, **m), "B": _row("B", 0.0, **n)}
    assert report.step_outcomes(rows, ("A", "B")) == ["win", "tie", "loss", "win", "tie"]
