"""The thesis's claims (Table 4.1, Fig. 4.24), checked on the MuJoCo plant by running the shipped
experiment files.  A claim that does not reproduce is a strict xfail with the measured numbers."""

from pathlib import Path

import pytest

from afismc.experiment import load_experiment, run_experiment

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("thesis_tables")

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"


def _rms(tmp_path_factory, name):
    results, _ = run_experiment(load_experiment(EXPERIMENTS / f"{name}.toml"),     # metrics only: no logs
                                tmp_path_factory.mktemp(name), plots=False, logs=False)
    assert all(r.ok for r in results), [r.error for r in results]
    return {r.case.name: r for r in results}


@pytest.fixture(scope="module")
def table4_1(tmp_path_factory):
    return _rms(tmp_path_factory, "table4_1")


@pytest.fixture(scope="module")
def step_compare(tmp_path_factory):
    return _rms(tmp_path_factory, "step_compare")


def rms(results, name):
    return results[name].metrics["rms_rad"]


BELIEFS = {"corrected": "", "as_printed": " (as printed)"}


def test_table4_1_cases_named_as_the_thesis(table4_1):
    assert {"AFISM", "AFISM+20%", "ISM", "ISM+20%"} <= set(table4_1)


def test_table4_1_same_reference_duration_and_limits(table4_1):
    cases = [r.case for r in table4_1.values()]
    assert len({(c.reference, c.duration_s, c.control_period_s) for c in cases}) == 1
    assert len({tuple(r.plant_info["torque_limit_nm"]) for r in table4_1.values()}) == 1
    afism, ism = table4_1["AFISM"].case.controller_params, table4_1["ISM"].case.controller_params
    for k in ("kp_per_s", "ki_per_s2", "gamma_nm", "phi_rad_s"):
        assert getattr(afism, k) == getattr(ism, k), k


@pytest.mark.parametrize("belief", BELIEFS)
@pytest.mark.parametrize("unc", ["", "+20%"])
def test_afism_beats_ism(table4_1, belief, unc):
    sfx = BELIEFS[belief]
    assert rms(table4_1, f"AFISM{unc}{sfx}") < rms(table4_1, f"ISM{unc}{sfx}")


@pytest.mark.parametrize("belief", BELIEFS)
@pytest.mark.parametrize("ctrl", ["AFISM", "ISM"])
def test_uncertainty_raises_error(table4_1, belief, ctrl):
    sfx = BELIEFS[belief]
    assert rms(table4_1, f"{ctrl}+20%{sfx}") > rms(table4_1, f"{ctrl}{sfx}")


def test_rows_at_or_below_thesis_rms(table4_1):
    for name, res in table4_1.items():
        assert res.metrics["rms_rad"] <= res.case.thesis["rms_rad"], name
        assert res.metrics["saturation_fraction"] < 0.01, name


@pytest.mark.xfail(strict=True, reason=(
    "Fig. 4.24's claim (AFISMC lower rise time, settling time and undershoot than ISMC) does not "
    "reproduce under the default reading on this step (0.1 rad on every joint at once, shared base "
    "gains), measured per joint 1/2/3: rise AFISM 0.079/0.185/0.193 s vs ISM 0.090/0.179/0.180 s; "
    "settling 0.418/0.273/0.296 s vs 0.374/0.268/0.277 s; undershoot (joint 1) 8.7 % vs 7.4 %. Under "
    "every reading and on every step (per link too): tests/test_readings.py and the report's readings "
    "section."))
def test_fig_4_24_step_claim(step_compare):
    a, i = step_compare["AFISM"].metrics, step_compare["ISM"].metrics
    for j in range(3):
        assert a["rise_time_s"][j] <= i["rise_time_s"][j]
        assert a["settling_time_s"][j] <= i["settling_time_s"][j]
        assert a["undershoot_pct"][j] <= i["undershoot_pct"][j]


def test_plus_20_percent_rows_use_the_one_stated_combination(table4_1):
    from afismc.sim.uncertainty import THESIS_20_PERCENT, UncertaintyConfig
    for name, res in table4_1.items():
        expected = THESIS_20_PERCENT if "+20%" in name else UncertaintyConfig()
        assert res.case.uncertainty == expected, name
    assert table4_1["ISM+20%"].plant_info["link_mass_kg"] == pytest.approx([1.2, 1.2, 1.2])


# --- PUMA 560 (Table 4.2 and the cross-paper comparison) -------------------------------------

@pytest.fixture(scope="module")
def puma560(tmp_path_factory):
    return _rms(tmp_path_factory, "puma560")


@pytest.fixture(scope="module")
def puma560_compare(tmp_path_factory):
    return _rms(tmp_path_factory, "puma560_compare")


def test_table4_2_afism_at_or_below_the_thesis(puma560):
    r = puma560["AFISM"]
    assert r.case.plant.weld == ("j1", "j2", "j3")
    assert r.metrics["rms_rad"] <= r.case.thesis["rms_rad"] == 0.0001517
    assert r.metrics["eq41_as_printed_mean_m"] > 0.0          # the tool point is off the wrist centre


@pytest.mark.parametrize("sfx", ["", "+20%"])
def test_puma_afism_beats_ism(puma560, sfx):
    assert rms(puma560, f"AFISM{sfx}") < rms(puma560, f"ISM{sfx}")


def test_puma_model_errors_cost(puma560):
    for c in ("AFISM", "ISM"):
        assert rms(puma560, f"{c}+20%") > 10 * rms(puma560, c)
        assert rms(puma560, f"{c} no-friction belief") > 10 * rms(puma560, c)


def test_compare_is_on_one_plant_and_reference(puma560_compare):
    cases = [r.case for r in puma560_compare.values()]
    assert len({(c.reference, c.duration_s, c.plant, c.belief) for c in cases}) == 1
    assert cases[0].plant.weld == ("j4", "j5", "j6")
    assert {c.controller for c in cases} == {"pid", "fopid", "fuzzy_pid", "fo_fuzzy_pid", "ismc", "afismc"}


@pytest.mark.xfail(strict=True, reason=(
    "With every controller tuned by Optuna's TPE (48 runs each, the same procedure), the PID family "
    "ranks FO-Fuzzy-PID 4.34e-4 < PID 5.91e-4 < FOPID 6.84e-4 < Fuzzy-PID 7.28e-4 rad, not in the "
    "quoted order (FO-Fuzzy-PID < FOPID < Fuzzy-PID < PID); the weaker random search of the first "
    "release had reproduced it."))
def test_compare_ranking_of_the_pid_family_matches_the_quoted_one(puma560_compare):
    """Quoted (Mohammed et al. 2016): FO-Fuzzy-PID < FOPID < Fuzzy-PID < PID."""
    quoted = ["FO-Fuzzy-PID", "FOPID", "Fuzzy-PID", "PID"]
    ours = sorted(quoted, key=lambda n: rms(puma560_compare, n))
    assert ours == quoted


def test_compare_sliding_modes_lead(puma560_compare):
    best_pid = min(rms(puma560_compare, n) for n in ("PID", "FOPID", "Fuzzy-PID", "FO-Fuzzy-PID"))
    assert rms(puma560_compare, "AFISMC") < rms(puma560_compare, "ISMC") < best_pid


# --- Table 4.1 in magnitude (experiments/table4_1_thesis_setup.toml, the search's best setup) -----

@pytest.fixture(scope="module")
def thesis_setup(tmp_path_factory):
    return _rms(tmp_path_factory, "table4_1_thesis_setup")


def test_thesis_like_setup_keeps_table_4_1s_orderings(thesis_setup):
    assert rms(thesis_setup, "AFISM") < rms(thesis_setup, "ISM")
    assert rms(thesis_setup, "AFISM+20%") < rms(thesis_setup, "ISM+20%")
    assert rms(thesis_setup, "AFISM+20%") > rms(thesis_setup, "AFISM")
    assert rms(thesis_setup, "ISM+20%") > rms(thesis_setup, "ISM")


def test_thesis_like_setup_matches_table_4_1_within_2x(thesis_setup):
    """The search's best setup (experiments/table4_1_thesis_setup.toml) puts every row within 2x of
    the thesis's figure, and ISM chatters there (the report says so: the thesis calls it chattering-free)."""
    for name, r in thesis_setup.items():
        assert 0.5 <= r.metrics["rms_rad"] / r.case.thesis["rms_rad"] <= 2.0, name
    chat = {name: r.metrics["chattering_nm_per_s"] for name, r in thesis_setup.items()}
    assert chat["ISM"] > 100 * chat["AFISM"]
