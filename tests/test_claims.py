"""AFISMC's claim on work nobody tuned on: the claims matrix (experiments/claims.toml), run whole.

The matrix takes 15 s on 2 cores warm but 80 s with every kernel compiled cold (a fresh clone), so
its tests are marked slow: `make test-long` (which CI runs after `make test`) runs them; the tests
that need no matrix stay in `make test`.  Its goal (AFISMC's RMS at
or below ISMC's in 90 % of the fair cells) is not met: that test is a strict expected failure with
the numbers; the chattering goal and what the ablation found are asserted.  Each fair cell's
verdict is checked against the committed report (reports/claims.json): a cell the report says
AFISMC wins must still be won, a cell it loses is a strict expected failure naming its numbers.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from afismc.controllers.afismc import READING_2019_LITERAL, READING_DEFAULT, AFISMCConfig
from afismc.controllers.ismc import ISMCConfig
from afismc.experiment import load_experiment
from afismc.studies.claims import analyse
from afismc.studies.study import run_study

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("claims")

ROOT = Path(__file__).resolve().parent.parent
REPORTED = json.loads((ROOT / "reports" / "claims.json").read_text())


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    exp = load_experiment(ROOT / "experiments" / "claims.toml")
    out = tmp_path_factory.mktemp("claims")
    run_study(exp.study, out)
    return analyse(exp.study, exp.claims, out / "claims")


def _fair(result):
    return [c for c in result["cells"] if c.get("fair")]


@pytest.mark.slow
def test_the_matrix_is_the_documented_one(matrix):
    axes = matrix["axes"]
    assert len(axes["reference"]) == 12 and len(axes["start"]) == 2 and len(axes["uncertainty"]) == 6
    assert axes["controller"] == ["ISMC", "AFISMC", "ISMC slope-matched", "ISMC tuned", "AFISMC tuned",
                                  "AFISMC FIS-1 only", "AFISMC FIS-2 only", "SMC", "CTC"]
    c = matrix["counts"]
    # a step, a quintic and a line start at rest either way: their two starts are one run
    assert c["cells"] == 144 and c["duplicates"] == 3 * 2 * 6
    assert c["fair"] >= 90


@pytest.mark.slow
def test_afismc_chattering_within_1_5x_ismc_in_every_fair_cell(matrix):
    worst = max(_fair(matrix), key=lambda c: c["chattering_ratio"])
    assert worst["chattering_ratio"] <= 1.5, worst["levels"]


@pytest.mark.xfail(strict=True, reason=(
    "The claims matrix's RMS goal is not met: under the default reading (the rule's pick on the design "
    "set, experiments/readings.toml) AFISMC's RMS is at or below ISMC's in 91 of 107 fair cells (85 %), "
    "not 90 %; the baseline reading won 65 of 108, the 2019-literal 81 of 108. FIS-1 alone wins 88; "
    "FIS-2 alone 69. Numbers and cells: reports/thesis.md, reports/claims.md."))
@pytest.mark.slow
def test_afismc_rms_at_or_below_ismc_in_90_percent_of_fair_cells(matrix):
    c = matrix["counts"]
    assert c["at_or_below"] >= 0.9 * c["fair"]


@pytest.mark.slow
def test_fis1_alone_is_never_worse_than_ismc_by_more_than_one_percent(matrix):
    """The ablation: FIS-1 (the steeper switching function) is what AFISMC's wins come from."""
    worst = max(c["by_controller"]["AFISMC FIS-1 only"]["rms_rad"] / c["by_controller"]["ISMC"]["rms_rad"]
                for c in _fair(matrix))
    assert worst <= 1.01
    assert matrix["counts"]["ablation"]["AFISMC FIS-1 only"]["wins_vs_baseline"] >= 0.8 * matrix["counts"]["fair"]


def test_the_slope_matched_ismc_is_as_steep_as_fis1_at_zero():
    """The equal-effort baseline's phi is ISMC's divided by FIS-1's slope u'(0), as the controller
    computes it (the file holds a number; this holds the number to the law)."""
    from types import SimpleNamespace

    from afismc.controllers import fuzzy
    from afismc.controllers.ismc import ismc_params

    exp = load_experiment(ROOT / "experiments" / "claims.toml")
    ismc = next(c for c in exp.study.cells if c.controller == "ismc" and c.controller_params.phi_rad_s == (0.25,))
    matched = next(c for c in exp.study.cells if c.controller == "ismc" and c.controller_params.phi_rad_s != (0.25,))
    ismc = next(c for c in exp.study.cells if c.controller == "ismc" and c.controller_params.kp_per_s == (40.0,)
                and c.reference == matched.reference and c.start == matched.start
                and c.uncertainty == matched.uncertainty)
    ctx = SimpleNamespace(n_joints=3, dt_s=0.001)
    slope = ismc_params(ismc.controller_params, ctx, fis1=fuzzy.fis1()).switch_slope
    assert matched.controller_params.phi_rad_s[0] == pytest.approx(0.25 / slope, rel=1e-4)
    assert dataclasses.replace(matched.controller_params, phi_rad_s=(0.25,)) == ismc.controller_params


@pytest.mark.slow
def test_every_baseline_gets_a_verdict_with_its_statistics(matrix):
    """Against ISMC and the slope-matched ISMC, and each ablation against ISMC: W / T / L summing to
    the pair's fair cells, a sign test and an interval that holds the geometric mean."""
    v = matrix["counts"]["verdict"]
    assert set(v) == {"AFISMC vs ISMC", "AFISMC vs ISMC slope-matched", "AFISMC vs ISMC tuned",
                      "AFISMC FIS-1 only vs ISMC", "AFISMC FIS-2 only vs ISMC", "AFISMC tuned vs ISMC tuned"}
    assert v["AFISMC vs ISMC"]["n"] == matrix["counts"]["fair"]
    for x in v.values():
        assert x["wins"] + x["ties"] + x["losses"] == x["n"] > 90
        assert 0.0 < x["sign_test_p"] <= 1.0 and x["groups"] == 12
        assert x["ci"][0] <= x["geomean_ratio"] <= x["ci"][1]
    fair = [c for c in matrix["cells"] if c.get("fair")]
    assert sum(c["outcome"]["ISMC"] == "win" for c in fair) == v["AFISMC vs ISMC"]["wins"]
    # ties are not wins: "at or below" counts them, the verdict does not (a loss is never at or below)
    w = v["AFISMC vs ISMC"]
    assert w["wins"] <= matrix["counts"]["at_or_below"] <= w["wins"] + w["ties"]


@pytest.mark.slow
def test_the_2019_literal_reading_chatters_and_the_default_does_not(matrix):
    """The fix: one transient cell (circle fast, at rest, +20 %) under both readings."""
    exp = load_experiment(ROOT / "experiments" / "claims.toml")
    cell = next(i for i, c in enumerate(exp.study.cells)
                if c.controller == "afismc" and c.controller_params.fuzzy_gains and c.controller_params.fuzzy_switching
                and c.reference.kind == "circle" and c.reference.period_s == 2.0
                and c.start == "at_rest_on_reference" and c.uncertainty.param_delta == 0.2)
    ismc = next(i for i, c in enumerate(exp.study.cells)
                if c.controller == "ismc" and c.reference == exp.study.cells[cell].reference
                and c.start == exp.study.cells[cell].start and c.uncertainty == exp.study.cells[cell].uncertainty)
    from afismc.sim.simulate import run_case
    literal = dataclasses.replace(exp.study.cells[cell], controller_params=dataclasses.replace(
        exp.study.cells[cell].controller_params, **READING_2019_LITERAL["afismc"]))
    base = run_case(exp.study.cells[ismc]).metrics["chattering_nm_per_s"]
    assert run_case(literal).metrics["chattering_nm_per_s"] > 10 * base
    assert run_case(exp.study.cells[cell]).metrics["chattering_nm_per_s"] <= 1.5 * base


def test_the_documented_default_reading_is_the_one_the_matrix_ran():
    """The docs' readings table, the config defaults, READING_DEFAULT and the committed matrix agree."""
    section = (ROOT / "docs" / "thesis" / "readings.md").read_text().split("\n## ", 1)[0]
    documented = dict(re.findall(r"^\| `(\w+)` \| `\"?([\w.]+)\"?` \|", section, flags=re.M))
    defaults = {f.name: f.default for f in dataclasses.fields(AFISMCConfig)}
    reading = READING_DEFAULT["afismc"]
    assert set(reading) <= set(documented)
    for key, value in reading.items():
        doc = tuple(float(x) for x in documented[key].split(",")) if isinstance(value, tuple) else documented[key]
        assert defaults[key] == value == doc, key
    for key, value in READING_DEFAULT["ismc"].items():
        assert {f.name: f.default for f in dataclasses.fields(ISMCConfig)}[key] == value, key
    assert {k: REPORTED["reading"]["AFISMC"][k] for k in reading} == {
        k: list(v) if isinstance(v, tuple) else v for k, v in reading.items()}


@pytest.mark.slow
def test_the_matrix_gives_what_the_report_says(matrix):
    """The committed report's counts are this code's counts (make report regenerates both)."""
    assert matrix["counts"] == REPORTED["counts"]


def _reported_cells():
    cells = [c for c in REPORTED["cells"] if c.get("fair")]
    params = []
    for c in cells:
        label = ", ".join(c["levels"].values())
        if c["win"]:
            params.append(pytest.param(c, id=label))
        else:
            reason = (f"AFISMC loses this cell: RMS {c['by_controller']['AFISMC']['rms_rad']:.4g} vs ISMC "
                      f"{c['by_controller']['ISMC']['rms_rad']:.4g} rad (ratio {c['rms_ratio']:.4f})")
            params.append(pytest.param(c, id=label, marks=pytest.mark.xfail(strict=True, reason=reason)))
    return params


@pytest.mark.slow
@pytest.mark.parametrize("reported", _reported_cells())
def test_afismc_rms_at_or_below_ismc_in_the_cell(matrix, reported):
    cell = next(c for c in matrix["cells"] if c["levels"] == reported["levels"])
    by = cell["by_controller"]
    assert by["AFISMC"]["rms_rad"] <= by["ISMC"]["rms_rad"]
    assert np.isclose(cell["rms_ratio"], reported["rms_ratio"], rtol=1e-9)


def test_a_cell_where_both_laws_are_exact_is_judged_not_divided_by_zero():
    from afismc.studies.claims import judge

    exact = {"rms_rad": 0.0, "chattering_nm_per_s": 0.0, "saturation_fraction": 0.0, "ok": True}
    cell = judge(exact, dict(exact), 0.05, 1.5)
    assert cell["fair"] and cell["rms_ratio"] == 1.0 and cell["win"] and cell["calm"]


@pytest.mark.slow   # (make test-long: 14 s of loading the 2,305-case realism study)
def test_the_realism_study_is_the_committed_grid():
    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "realism.toml")
    axes = {a.name: a.labels for a in exp.study.axes}
    assert axes["delay"] == ("0 ms", "1 ms", "2 ms", "3 ms") and axes["lag"] == ("0 ms", "5 ms", "10 ms", "20 ms")
    assert len(axes["sensing"]) == 3 and len(axes["reference"]) == 12
    assert exp.claims.equal_effort == ("ISMC slope-matched", "ISMC tuned")
    assert exp.claims.equal_budget == ("AFISMC tuned", "ISMC tuned")
    delays = sorted({c.actuator.delay_s for c in exp.study.cells})
    assert delays == [0.0, 0.001, 0.002, 0.003]
    assert {c.controller_params.believed_delay_s for c in exp.study.cells if c.controller == "ismc"} == {0.0}
