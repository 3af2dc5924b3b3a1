"""PUMA 560: the MJCF against an independent RNEA of the same parameter set, welding, controllers."""

import dataclasses
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from afismc.controllers import REGISTRY, Context, make_controller
from afismc.controllers.fopid import gl_apply, gl_weights
from afismc.errors import ConfigError
from afismc.robots import make_belief
from afismc.robots.puma560 import Puma560Belief, Puma560Params, forward_tool
from afismc.sim.case import case_from_dict
from afismc.sim.plant import Plant, PlantOptions
from afismc.sim.simulate import run_case

WELDINGS = {
    "full": ((), ()),
    "wrist_welded": (("j4", "j5", "j6"), (0.3, -0.5, 1.0)),
    "joints123_welded": (("j1", "j2", "j3"), (0.2, -1.0, 1.5)),
}


def _plant(weld=(), weld_rad=(), **kw):
    return Plant(PlantOptions(model="puma560", weld=weld, weld_rad=weld_rad, **kw), 0.001)


@pytest.mark.parametrize("welding", list(WELDINGS))
def test_mujoco_equals_rnea_at_random_states(welding):
    """M(q) (with motor inertia), C(q, dq) dq + g(q) and g(q) to 1e-9 at 250 random states."""
    weld, weld_rad = WELDINGS[welding]
    plant = _plant(weld, weld_rad)
    belief = Puma560Belief("no_friction", weld, weld_rad)        # MuJoCo's qfrc_bias has no friction
    rng = np.random.default_rng(17)
    n = plant.n_joints
    worst = np.zeros(3)
    for _ in range(250):
        q = rng.uniform(-math.pi, math.pi, n)
        dq = rng.uniform(-3.0, 3.0, n)
        plant.reset(q, dq)
        M, N = plant.mass_matrix(), plant.bias_forces()
        plant.reset(q, np.zeros(n))
        G = plant.bias_forces()
        worst = np.maximum(worst, [np.abs(M - belief.mass_matrix(q)).max(), np.abs(N - belief.bias(q, dq)).max(),
                                   np.abs(G - belief.gravity(q)).max()])
    assert worst.max() <= 1e-9, worst
    # and a state where gravity and Coriolis are large, so the comparison is not of small numbers
    assert np.abs(G).max() > 1.0 or welding == "joints123_welded"


def test_the_plant_has_the_published_inertias_in_effect():
    """Link 3's published inertia is invalid for MuJoCo; the model's transfer changes nothing:
    the RNEA with the *published* values equals MuJoCo, while the model's own values differ."""
    m = _plant().model
    body3 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link3")
    i3 = m.body_inertia[body3]
    published = np.array(Puma560Params().inertia_kg_m2[2])
    assert not np.allclose(np.sort(i3), np.sort(published))               # the file's values differ
    a, b, c = np.sort(published)
    assert a + b < c                                                        # published: invalid
    a, b, c = np.sort(i3)
    assert a + b >= c                                                       # the file's: valid


def test_friction_and_motor_inertia_options():
    plant = _plant()
    belief = Puma560Belief("nominal")
    q, dq = np.full(6, 0.3), np.linspace(-1, 1, 6)
    plant.reset(q, dq)
    mujoco.mj_forward(plant.model, plant.data)
    assert np.allclose(-plant.data.qfrc_passive, belief.friction(dq), atol=1e-12)
    assert np.allclose(belief.bias(q, dq), Puma560Belief("no_friction").bias(q, dq) + belief.friction(dq))
    rigid = Puma560Belief("rigid")
    diff = belief.mass_matrix(q) - rigid.mass_matrix(q)
    assert np.allclose(diff, np.diag(Puma560Params().armature_kg_m2()), atol=1e-12)
    off = _plant(armature_kg_m2=(0.0,), damping_nm_s_per_rad=(0.0,))
    off.reset(q, dq)
    assert np.abs(off.mass_matrix() - rigid.mass_matrix(q)).max() <= 1e-9


def test_tool_point_matches_the_site_and_is_off_the_wrist_centre():
    rng = np.random.default_rng(3)
    plant = _plant()
    wrist = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "link6")
    for _ in range(20):
        q = rng.uniform(-2, 2, 6)
        plant.reset(q, np.zeros(6))
        assert np.abs(plant.tip_position() - forward_tool(q)).max() <= 1e-12
        assert np.linalg.norm(plant.tip_position() - plant.data.xpos[wrist]) == pytest.approx(0.1, abs=1e-12)


def test_welding_fixes_the_bodies_at_the_pose():
    weld, weld_rad = WELDINGS["joints123_welded"]
    welded = _plant(weld, weld_rad)
    full = _plant()
    q_wrist = np.array([0.4, -0.2, 0.9])
    welded.reset(q_wrist, np.zeros(3))
    full.reset(np.concatenate([weld_rad, q_wrist]), np.zeros(6))
    assert welded.joint_names == ("j4", "j5", "j6") and welded.n_joints == 3
    assert welded.model.nu == 3 and welded.model.njnt == 3
    assert np.abs(welded.data.xpos - full.data.xpos).max() <= 1e-12
    assert np.allclose(welded.torque_limit_nm, [24.2, 20.1, 21.3])


@pytest.mark.parametrize("weld, weld_rad, message", [
    (("j7",), (0.0,), r"no joint 'j7'; allowed: j1, j2, j3, j4, j5, j6"),
    (("j2",), (1.5,), r"j2 = 1.5 rad is outside its range \[-3.927, 0.7854\] rad"),
    (("j2", "j3"), (0.0,), r"names 2 joints but plant.weld_rad has 1 angles"),
    (("j2", "j2"), (0.0, 0.1), r"names a joint twice"),
])
def test_welding_errors(weld, weld_rad, message):
    with pytest.raises(ConfigError, match=message):
        _plant(weld, weld_rad)


def test_belief_model_pairs_are_checked():
    with pytest.raises(ConfigError, match=r"key 'belief' = 'corrected' is not allowed for model 'puma560'; "
                                          r"allowed: 'mujoco', 'nominal', 'no_friction', 'rigid'"):
        make_belief(PlantOptions(model="puma560"), "corrected")


@pytest.mark.parametrize("name", sorted(REGISTRY))
@pytest.mark.parametrize("welding", ["wrist_welded", "joints123_welded"])
def test_every_controller_runs_on_the_puma(name, welding):
    weld, weld_rad = WELDINGS[welding]
    opts = PlantOptions(model="puma560", weld=weld, weld_rad=weld_rad)
    plant = Plant(opts, 0.001)
    ctx = Context(make_belief(opts, "nominal"), plant.n_joints, 0.001, plant.torque_limit_nm)
    ctrl = make_controller(name, {}, ctx)
    rng = np.random.default_rng(0)
    for batch in (1, 4):
        ctrl.reset(batch)
        for _ in range(20):
            q, dq = rng.normal(0, 1, (2, batch, 3))
            tau = ctrl(q, dq, q + 0.01, dq, np.zeros((batch, 3)))
            assert tau.shape == (batch, 3) and np.all(np.isfinite(tau))
            assert np.all(np.abs(tau) <= plant.torque_limit_nm)


def test_a_puma_case_runs_and_tracks():
    case = case_from_dict({}, {
        "name": "p", "controller": "afismc", "belief": "nominal", "duration_s": 1.0,
        "plant": {"model": "puma560", "weld": ["j1", "j2", "j3"], "weld_rad": [0.0, -0.7854, 1.5708]},
        "reference": {"kind": "sine", "amplitude_rad": [0.5, 0.4, 0.6]},
        "controller_params": {"gamma_nm": [2.0]}})
    r = run_case(case)
    assert r.ok and r.metrics["rms_rad"] < 1e-5
    assert r.signals["tip_m"].shape == (1000, 3)
    assert np.abs(r.signals["tip_m"] - r.signals["tip_des_m"]).max() < 1e-5
    moved = np.linalg.norm(r.signals["tip_des_m"] - r.signals["tip_des_m"][0], axis=1).max()
    assert moved > 0.03                                    # the tool point does move with the wrist


# --- the fractional operators ---------------------------------------------------------------

@pytest.mark.parametrize("order", [-1.0, -0.5, 0.5, 1.0, 0.3])
@pytest.mark.parametrize("p", [1.0, 2.0])
def test_gruenwald_letnikov_against_closed_form(order, p):
    """D^a t^p = Gamma(p + 1) / Gamma(p + 1 - a) t^(p - a); GL is first-order in h."""
    for h, tol in ((1e-3, 2e-3), (1e-4, 2e-4)):
        t = np.arange(0, 1.0 + h / 2, h)
        approx = gl_apply(t**p, h, order)
        exact = math.gamma(p + 1) / math.gamma(p + 1 - order) * t[-1] ** (p - order)
        assert abs(approx[-1] - exact) <= tol * abs(exact) * 3, (h, approx[-1], exact)


def test_gl_weights_integer_orders():
    assert np.allclose(gl_weights(1.0, 4), [1, -1, 0, 0])
    assert np.allclose(gl_weights(2.0, 4), [1, -2, 1, 0])
    assert np.allclose(gl_weights(-1.0, 4), [1, 1, 1, 1])


def test_fopid_with_integer_orders_is_a_pid_of_backward_differences():
    """lambda = mu = 1: the GL integral is h sum e (current sample included), D^1 e the difference."""
    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, np.full(3, 1e6))
    c = make_controller("fopid", {"lambda_order": 1.0, "mu_order": 1.0, "memory_s": 5.0,
                                  "gravity_compensation": False, "kp_nm_per_rad": 2.0,
                                  "ki_nm_per_rad_s": 3.0, "kd_nm_s_per_rad": 0.5}, ctx)
    c.reset(1)
    rng = np.random.default_rng(4)
    es = rng.normal(0, 0.1, (50, 1, 3))
    z = np.zeros((1, 3))
    prev = np.zeros((1, 3))
    total = np.zeros((1, 3))
    for e in es:
        tau = c(e, z, z, z, z)
        total += e * 0.001
        expected = -2.0 * e - 3.0 * total - 0.5 * (e - prev) / 0.001
        assert np.allclose(tau, expected, rtol=1e-9, atol=1e-9)
        prev = e


def test_tuning_improves_on_the_start_with_a_small_budget(tmp_path):
    from afismc.experiment import load_experiment
    from afismc.studies.tuning import candidates, tune_experiment

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "puma560_compare.toml")
    for sampler in ("tpe", "random"):
        cfg = dataclasses.replace(exp.tuning, budget=6, duration_s=0.5, cases=("PID",), sampler=sampler)
        out = tune_experiment(exp, cfg, tmp_path / sampler)
        r = out["results"][0]
        finite = [v for v in r["trace"] if v is not None]
        assert len(r["trace"]) == 6 and r["best_value"] == min(finite) <= r["start_value"] == r["trace"][0]
        assert set(r["tuned"]) == {"kp_nm_per_rad", "ki_nm_per_rad_s", "kd_nm_s_per_rad"}
        assert Path(r["history_png"]).stat().st_size > 5_000
    # the TPE search is seeded: the same trials again (from a fresh journal)
    again = tune_experiment(exp, dataclasses.replace(cfg, sampler="tpe"), tmp_path / "tpe2")
    assert again["results"][0]["trace"] == json.loads((tmp_path / "tpe" / "puma560_compare" / "tuning.json")
                                                      .read_text())["results"][0]["trace"]
    # the draws are seeded: the same candidates twice, other candidates for another seed
    params = exp.cases[0].controller_params
    ctrl = exp.cases[0].controller
    a = candidates(ctrl, params, 5, 10.0, np.random.default_rng(1))
    b = candidates(ctrl, params, 5, 10.0, np.random.default_rng(1))
    assert a == b and a[0] == params and len(set(a)) == 5
    fo = candidates(exp.cases[1].controller, exp.cases[1].controller_params, 20, 10.0, np.random.default_rng(0))
    assert all(0.5 <= c.lambda_order <= 1.5 for c in fo[1:])


def test_puma_run_is_logged_and_drawn(tmp_path):
    from afismc.experiment import default_sinks, load_experiment
    from afismc.logs.mcap_log import read_mcap

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "puma560.toml")
    case = dataclasses.replace(exp.cases[0], duration_s=0.3)
    res = run_case(case, sinks=tuple(default_sinks(exp, case, tmp_path)))
    run = read_mcap(tmp_path / "AFISM.mcap")
    assert run.message_counts["/joint_states"] == 300 and run.joint_names == ["j4", "j5", "j6"]
    m = mujoco.MjModel.from_xml_string(run.attachments["plant.xml"].decode())
    assert m.njnt == 3 and m.nu == 3                      # the welded model, as it ran
    assert (tmp_path / "AFISM.rrd").stat().st_size > 100_000
    assert res.ok


def test_a_stopped_tuning_resumes_from_its_journal(tmp_path):
    from afismc.experiment import load_experiment
    from afismc.studies.tuning import tune_experiment

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "puma560_compare.toml")
    cfg = dataclasses.replace(exp.tuning, budget=4, duration_s=0.3, cases=("ISMC",))
    whole = tune_experiment(exp, dataclasses.replace(cfg, budget=8), tmp_path / "whole")["results"][0]
    tune_experiment(exp, cfg, tmp_path / "parts")                       # stopped after 4 trials ...
    resumed = tune_experiment(exp, dataclasses.replace(cfg, budget=8), tmp_path / "parts")["results"][0]
    assert resumed["trace"][:4] == whole["trace"][:4] and len(resumed["trace"]) == 8
    other = dataclasses.replace(cfg, budget=8, duration_s=0.4)            # ... but not into another config
    with pytest.raises(ConfigError, match="holds a tuning of another config"):
        tune_experiment(exp, other, tmp_path / "parts")


def test_tune_cli(tmp_path):
    from click.testing import CliRunner

    from afismc.apps.cli import main

    src = (Path(__file__).resolve().parent.parent / "experiments" / "puma560_compare.toml").read_text()
    path = tmp_path / "cmp.toml"
    path.write_text(src.replace('cases = ["PID", "FOPID", "Fuzzy-PID", "FO-Fuzzy-PID", "ISMC", "AFISMC"]',
                                'cases = ["FOPID"]').replace("duration_s = 3.0", "duration_s = 0.3"))
    r = CliRunner().invoke(main, ["tune", str(path), "--budget", "3", "--out", str(tmp_path / "runs")])
    assert r.exit_code == 0, r.output
    assert "lambda_order = " in r.output and "kp_nm_per_rad = [" in r.output
    out = json.loads((tmp_path / "runs" / "cmp" / "tuning.json").read_text())
    assert out["tuning"]["budget"] == 3 and len(out["results"][0]["trace"]) == 3
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace('"PID", "FOPID"', '"PDI", "FOPID"'))
    r = CliRunner().invoke(main, ["tune", str(bad)])
    assert r.exit_code == 2 and "tuning.cases' names 'PDI', not a case" in r.output


def test_the_mass_matrix_pass_is_the_full_pass_at_rest_without_gravity_to_the_bit():
    """M's columns go through puma560._pass_acceleration, which drops what is zero at zero velocity
    and gravity and before the accelerated joint: its torques from that joint on are _pass's there
    to the bit (random angles and accelerations of one joint; the ones before it are M's entries
    above the diagonal, mirrored from below: M is symmetric to the bit), and the belief's work
    space, kept between calls, changes no later result."""
    from afismc.robots import puma560 as pm

    b = pm.Puma560Belief("nominal")
    links = b._links
    rng = np.random.default_rng(21)
    Rs, pstar, F, Nm, v = pm._workspace(6)
    zero = np.zeros(6)
    for _ in range(200):
        q, ddq, first = rng.uniform(-np.pi, np.pi, 6), np.zeros(6), rng.integers(0, 6)
        ddq[first] = rng.choice([1.0, -2.5])
        pm._frames(links, q, Rs, pstar)
        full, fast = np.empty(6), np.empty(6)
        pm._pass(links, Rs, pstar, zero, ddq, 0.0, full, F, Nm, v)
        pm._pass_acceleration(links, Rs, pstar, ddq, fast, F, Nm, v, first)
        assert np.array_equal(full[first:], fast[first:])
    q, dq = rng.uniform(-3, 3, (50, 6)), rng.normal(0, 2, (50, 6))
    M1, N1 = np.empty((50, 6, 6)), np.empty((50, 6))
    b.terms_into(q, dq, M1, N1)
    assert np.array_equal(M1, M1.transpose(0, 2, 1))
    for r in range(3):                              # a column's entries from the diagonal down: the full pass's
        pm._frames(links, q[r], Rs, pstar)
        for c in range(6):
            ddq, col = np.zeros(6), np.empty(6)
            ddq[c] = 1.0
            pm._pass(links, Rs, pstar, zero, ddq, 0.0, col, F, Nm, v)
            col[c] += b._arm[c]
            assert np.array_equal(M1[r, c:, c], col[c:])
    M2, N2 = np.empty((50, 6, 6)), np.empty((50, 6))
    for r in range(50):
        b.terms_into(q[r:r + 1], dq[r:r + 1], M2[r:r + 1], N2[r:r + 1])
    assert np.array_equal(M1, M2) and np.array_equal(N1, N2)
