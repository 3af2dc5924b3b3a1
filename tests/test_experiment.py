"""Experiment files, the control loop and the summary.json contract."""

import json
import textwrap

import numpy as np
import pytest

from afismc import metrics, references
from afismc.config import ConfigError
from afismc.case import case_from_dict
from afismc.experiment import load_experiment, run_experiment
from afismc.simulate import run_case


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
    ("belief = 'exact'", r"key 'belief' = 'exact' is not allowed; allowed: 'corrected', 'as_printed'"),
    ("[cases.controller_params]\ngama_nm = 3.0", r"unknown key 'controller_params.gama_nm'"),
    ("[cases.controller_params]\ngamma_nm = -3.0", r"controller_params.gamma_nm\[0\]' = -3.0 is out of range"),
    ("[cases.plant]\nintegrator = 'rk4'", r"'plant.integrator' = 'rk4' is not allowed; allowed: 'RK4'"),
    ("[cases.reference]\nkind = 'spiral'", r"'reference.kind' = 'spiral' is not allowed; allowed: 'ramp'"),
    ("[cases.reference]\nkind = 'sine'\nrate_rad_s = 1.0", r"unknown key 'reference.rate_rad_s'"),
    ("[cases.uncertainty]\nparam_delta = 'x'", r"'uncertainty.param_delta' = 'x' must be a number"),
    ("[cases.thesis]\nrms = 1.0", r"'thesis.rms' is not a metric; allowed: .*rms_rad"),
    ("control_period_s = 0.0015", r"control_period_s = 0.0015 is not an integer multiple"),
    ("[cases.reference]\nkind = 'line'\nend_m = [0.9, 0.0]\nmove_time_s = 0.1", r"leaves the workspace: .*reachable radius"),
])
def test_bad_input_names_file_and_key(tmp_path, snippet, message):
    text = BASE + snippet + "\n"
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)


def test_unknown_controller_in_file(tmp_path):
    path = write(tmp_path, BASE.replace('"ismc"', '"lqr"'))
    with pytest.raises(ConfigError, match=r"x.toml.*unknown controller 'lqr'; known: afismc, ctc, fo_fuzzy_pid, fopid, fuzzy_pid, ismc, pid, smc"):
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


@pytest.mark.parametrize("cfg", [
    references.RampRef(rate_rad_s=(0.1, -0.2, 0.3)),
    references.SineRef(amplitude_rad=(0.3,), frequency_hz=(0.5, 1.0, 0.25), phase_rad=(0.1,)),
    references.QuinticRef(q1_rad=(0.5, -0.4, 0.2), move_time_s=1.5, start_time_s=0.2),
    references.LineRef(),
    references.CircleRef(),
])
def test_reference_derivatives_are_consistent(cfg):
    t = np.linspace(0, 2.0, 4001)
    q, dq, ddq = references.sample(cfg, t, 3)
    h = t[1] - t[0]
    assert np.abs(np.gradient(q, h, axis=0)[2:-2] - dq[2:-2]).max() < 1e-4
    assert np.abs(np.gradient(dq, h, axis=0)[2:-2] - ddq[2:-2]).max() < 1e-2 * max(1, np.abs(ddq).max())


def test_cartesian_reference_follows_path():
    from afismc import kinematics
    cfg = references.CircleRef()
    t = np.linspace(0, 4, 200)
    q, _, _ = references.sample(cfg, t, 3)
    p = kinematics.forward(q)[:, :2]
    assert np.allclose(np.linalg.norm(p - np.array(cfg.center_m), axis=1), cfg.radius_m, atol=1e-12)


def test_reference_only_moves_chosen_joints():
    q, dq, _ = references.sample(references.RampRef(joints=(2,), q0_rad=(0.1,), rate_rad_s=(1.0,)),
                                 np.array([0.0, 1.0]), 3)
    assert np.allclose(q[1], [0.1, 1.1, 0.1]) and np.allclose(dq[1], [0, 1, 0])


def test_step_metrics_on_known_first_order_response():
    t = np.arange(0, 5, 0.001)
    tau_s = 0.5
    y = 1 - np.exp(-t / tau_s)
    m = metrics.step_metrics(t, y[:, None], [0.0], [1.0], 0.0)
    assert m["rise_time_s"][0] == pytest.approx(tau_s * np.log(9), abs=2e-3)
    assert m["settling_time_s"][0] == pytest.approx(tau_s * np.log(50), abs=2e-3)
    assert m["overshoot_pct"][0] == 0.0 and m["undershoot_pct"][0] == 0.0
    y2 = 1 - np.exp(-t) * np.cos(5 * t) - 0.1 * np.sin(20 * t) * np.exp(-10 * t)
    m2 = metrics.step_metrics(t, y2[:, None], [0.0], [1.0], 0.0)
    assert m2["overshoot_pct"][0] > 10 and m2["undershoot_pct"][0] > 0


def test_itae_and_rms_on_known_error():
    t = np.arange(0, 2, 0.001)
    e = np.stack([np.full_like(t, 0.01), np.zeros_like(t)], axis=1)
    m = metrics.tracking_metrics(t, e, np.zeros_like(e), 0.001, np.array([1.0, 1.0]))
    assert m["itae_rad_s2"] == pytest.approx(0.01 * 2.0**2 / 2, rel=1e-3)
    assert m["rms_rad"] == pytest.approx(0.01 / np.sqrt(2))


def test_run_is_bit_identical_with_noise(tmp_path):
    raw = {"name": "n", "controller": "afismc", "duration_s": 0.3,
           "uncertainty": {"noise_q_rad": 1e-4, "param_delta": 0.1, "param_spread": 0.1,
                           "disturbance": "sine", "disturbance_nm": [0.5]}}
    a = run_case(case_from_dict({}, raw))
    b = run_case(case_from_dict({}, raw))
    for k in a.signals:
        assert a.signals[k].tobytes() == b.signals[k].tobytes(), k
    c = run_case(case_from_dict({}, {**raw, "seed": 1}))
    assert c.signals["q_rad"].tobytes() != a.signals["q_rad"].tobytes()


def test_divergence_keeps_samples_so_far():
    raw = {"name": "d", "controller": "pid", "duration_s": 5.0,
           "controller_params": {"kp_nm_per_rad": [-500.0]}}
    with pytest.raises(ConfigError):
        case_from_dict({}, raw)                   # negative gain refused at load
    raw["controller_params"] = {"kp_nm_per_rad": [0.0], "kd_nm_s_per_rad": [0.0], "ki_nm_per_rad_s": [0.0],
                                "gravity_compensation": False}
    raw["plant"] = {"max_joint_speed_rad_s": 3.0}
    res = run_case(case_from_dict({}, raw))
    assert res.error is not None and "diverged at t =" in res.error
    n = len(res.t_s)
    assert 0 < n < 5000 and all(len(v) == n for v in res.signals.values())
    assert np.all(np.isfinite(res.signals["q_rad"]))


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
