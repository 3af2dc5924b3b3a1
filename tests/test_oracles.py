"""Every fast path against its oracle: the fuzzy kernel, the beliefs' compiled calls, every
controller's compiled law against its numpy form, the compiled tick against the Python tick (bit
for bit), and the online metrics against the array definitions."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from afismc.controllers import REGISTRY, Context, fuzzy, make_controller
from afismc.robots import make_belief
from afismc.sim import metrics
from afismc.sim.case import case_from_dict
from afismc.sim.simulate import run_batch, run_case

LIMIT = np.full(3, 50.0)


@pytest.mark.parametrize("system", [fuzzy.fis1(), fuzzy.fis2(),
                                    fuzzy.fis2(fuzzy.Universe(-2.0, 3.0, 61), fuzzy.Universe(-1.0, 1.0, 21),
                                               fuzzy.Universe(0.0, 1.0, 41), fuzzy.Universe(-1.0, 1.0, 81))],
                         ids=["fis1", "fis2", "fis2_odd_steps"])
def test_fuzzy_kernel_equals_point_by_point_reference(system):
    """The few-point integration gives scikit-fuzzy's area and moment (the numpy transcription)."""
    rng = np.random.default_rng(11)
    lo, hi = system.input_universes[0].lo, system.input_universes[0].hi
    X = rng.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo), (4000, system.n_inputs))
    X[:50] = 0.0
    X[50:100] = fuzzy.triangle_vertices(system.input_universes[0], len(system.input_sets[0]))[
        rng.integers(0, len(system.input_sets[0]), (50, system.n_inputs)), 1]
    fast = np.stack(system(*X.T), -1)
    ref = np.stack(system.reference(*X.T), -1)
    assert np.abs(fast - ref).max() <= 1e-13 * max(1.0, abs(hi))


@pytest.mark.parametrize("model, name", [("planar3", "corrected"), ("planar3", "as_printed"),
                                         ("puma560", "nominal")])
def test_belief_compiled_calls_give_the_public_methods(model, name):
    """terms_into / gravity_into (what compiled code calls) equal mass_matrix, bias and gravity."""
    b = make_belief(model, name)
    n = b.n_joints
    rng = np.random.default_rng(5)
    q, dq = rng.uniform(-4, 4, (2, 300, n))
    M, N, g = np.empty((300, n, n)), np.empty((300, n)), np.empty((300, n))
    b.terms_into(q, dq, M, N)
    b.gravity_into(q, g)
    assert np.abs(M - b.mass_matrix(q)).max() <= 1e-14
    assert np.abs(N - b.bias(q, dq)).max() <= 1e-12
    assert np.array_equal(g, b.gravity(q))


CONTROLLER_PARAMS = [(name, {}) for name in sorted(REGISTRY)] + [
    ("ismc", {"switching": "sign"}), ("afismc", {"fuzzy_gains": False}), ("afismc", {"fuzzy_switching": False}),
    ("afismc", {"switching": "sign", "fuzzy_switching": False, "spread_kp": 0.9}), ("smc", {"switching": "sign"}),
    ("fopid", {"lambda_order": 0.7, "mu_order": 0.6, "memory_s": 0.01}), ("pid", {"gravity_compensation": False}),
    ("ismc", {"sliding_surface": "eq3.53", "phi_rule": "fixed"}),
    ("ismc", {"gamma_nm": [400.0], "phi_rad_s": [0.01]}),            # the phi rule binds
    ("afismc", {"sliding_surface": "eq3.53", "phi_rule": "fixed", "fis2_sign": "project", "gain_filter": "none"}),
    ("afismc", {"fis2_sign": "thesis", "gain_filter": "none"}),
    ("afismc", {"gamma_nm": [400.0], "phi_rad_s": [0.01], "fis2_sign": "project"}),
    ("ismc", {"gamma_nm": [400.0], "phi_rad_s": [0.01], "phi_rule": "per_joint"}),   # the per-joint rule binds
    ("afismc", {"gamma_nm": [400.0, 100.0, 20.0], "phi_rad_s": [0.01], "phi_rule": "per_joint"}),
    ("afismc", {"fis2_targets": "swapped", "spread_kp": 0.25, "e_scale_rad": [0.3], "de_scale_rad_s": [1.0]}),
    ("afismc", {"fis2_targets": "swapped", "fis2_sign": "project", "gain_filter": "none"}),
]


@pytest.mark.parametrize("belief", ["corrected", "as_printed"])
@pytest.mark.parametrize("name, params", CONTROLLER_PARAMS,
                         ids=[f"{n}-{i}" for i, (n, p) in enumerate(CONTROLLER_PARAMS)])
@pytest.mark.parametrize("batch", [1, 7])
def test_compiled_law_equals_numpy_law(name, params, belief, batch):
    """Every controller: the compiled law (its __call__) against its numpy form, over 30 ticks."""
    ctx = Context(make_belief("planar3", belief), 3, 0.001, LIMIT)
    fast, slow = make_controller(name, params, ctx), make_controller(name, params, ctx)
    fast.reset(batch)
    slow.reset(batch)
    rng = np.random.default_rng(1)
    for _ in range(30):
        q, dq = rng.normal(0, 1, (2, batch, 3))
        qd = q - rng.normal(0, 0.01, (batch, 3))
        dqd = dq - rng.normal(0, 0.1, (batch, 3))
        ddqd = rng.normal(0, 1, (batch, 3))
        a = fast(q, dq, qd, dqd, ddqd)
        b = slow.law_numpy(q, dq, qd, dqd, ddqd)
        assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(b).max())
        for s in fast.SIGNALS:
            ref = slow.signals[s]
            assert np.abs(fast.signals[s] - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max()), s
    assert fast.ticks == slow.ticks == 30


def _cases():
    puma = {"model": "puma560", "weld": ["j1", "j2", "j3"], "weld_rad": [0.0, -0.7854, 1.5708]}
    noisy = {"param_delta": 0.2, "input_gain_error": -0.2, "noise_q_rad": 1e-5, "noise_dq_rad_s": 1e-4,
             "disturbance": "sine", "disturbance_nm": [1.0]}
    wrist = {"model": "puma560", "weld": ["j4", "j5", "j6"], "weld_rad": [0.0, 0.0, 0.0]}
    quintic = {"kind": "quintic", "q0_rad": [0.0, -0.78, 1.57], "q1_rad": [0.5, -0.5, 1.2], "move_time_s": 0.5}
    raw = [
        {"name": "afismc", "controller": "afismc"},
        {"name": "ismc-sign", "controller": "ismc", "controller_params": {"switching": "sign"}},
        {"name": "afismc-printed-noisy", "controller": "afismc", "belief": "as_printed", "uncertainty": noisy},
        {"name": "ismc-step", "controller": "ismc", "reference": {"kind": "step", "height_rad": [0.3]}},
        {"name": "puma", "controller": "afismc", "belief": "nominal", "plant": puma,
         "reference": {"kind": "sine", "amplitude_rad": [0.5, 0.4, 0.6]}, "controller_params": {"gamma_nm": [2.0]}},
        {"name": "puma-wrist-welded", "controller": "ismc", "belief": "no_friction", "plant": wrist,
         "reference": quintic},
        {"name": "pid-noisy", "controller": "pid", "uncertainty": noisy},
        {"name": "ctc-circle", "controller": "ctc", "reference": {"kind": "circle", "period_s": 2.0},
         "start": "at_rest_on_reference"},
        {"name": "smc", "controller": "smc", "uncertainty": {"disturbance": "constant", "disturbance_nm": [0.5]}},
        {"name": "fopid-puma", "controller": "fopid", "belief": "no_friction", "plant": wrist, "reference": quintic},
        {"name": "fo-fuzzy-pid", "controller": "fo_fuzzy_pid", "controller_params": {"memory_s": 0.05}},
        {"name": "fuzzy-pid", "controller": "fuzzy_pid"},
        # the first physics step made in mj_step's own calls, for each integrator (afismc.sim.plant.step_mode):
        # two substeps a tick, a delayed and lagged motor, the poses read after its mj_forward
        *({"name": f"afismc-{integ}", "controller": "afismc", "control_period_s": 0.002,
           "plant": {"integrator": integ, "timestep_s": 0.001},
           "actuator": {"delay_s": 0.001, "time_constant_s": 0.002}}
          for integ in ("Euler", "implicit", "implicitfast")),
    ]
    return [case_from_dict({}, dict(r, duration_s=0.7)) for r in raw]


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c.name)
def test_compiled_tick_equals_python_tick_bit_for_bit(case):
    a = run_case(case, engine="compiled", flush_every=128)
    b = run_case(case, engine="python", flush_every=128)
    assert a.ok and b.ok
    assert list(a.signals) == list(b.signals)
    for k in b.signals:
        assert np.array_equal(a.signals[k], b.signals[k], equal_nan=True), k
    assert a.metrics == b.metrics


def test_compiled_tick_diverges_where_the_python_tick_does():
    case = _cases()[3]                                  # a 0.3 rad step: the joints speed up, then slow
    case = dataclasses.replace(case, plant=dataclasses.replace(case.plant, max_joint_speed_rad_s=5.0))
    a = run_case(case, engine="compiled")
    b = run_case(case, engine="python")
    assert not a.ok and a.error == b.error and "beyond the bound" in a.error
    assert len(a.t_s) == len(b.t_s) > 10
    assert np.array_equal(a.signals["q_rad"], b.signals["q_rad"])


@pytest.mark.parametrize("case", [_cases()[i] for i in (2, 3, 4, 7)], ids=lambda c: c.name)
def test_online_metrics_equal_the_array_definitions(case):
    """A study's metrics (accumulated tick by tick) against tracking_metrics of the record, and a
    step's figures against step_metrics of the record (exactly: the same samples, compared)."""
    res = run_case(case)
    online = run_batch([case]).metrics
    for key in metrics.ONLINE:
        if key in metrics.STEP and key not in res.metrics:      # not a step: no figures, online either
            assert np.isnan(online[key][0]).all(), key
            continue
        want = np.array(res.metrics[key], dtype=float)
        assert np.allclose(online[key][0], want, rtol=1e-12, atol=1e-300, equal_nan=True), key
    assert ("rise_time_s" in res.metrics) == (case.reference.kind == "step")


def test_online_step_figures_on_a_settling_and_an_unsettled_step():
    """Each branch of the online step figures against step_metrics: a joint that settles, one that
    never reaches 90 % and ends outside the band (None), one that does not step (None)."""
    t = np.arange(400) * 0.01
    y = np.stack([1 - np.exp(-t / 0.3) * np.cos(8 * t), 0.8 * (1 - np.exp(-t)), np.zeros_like(t)], -1)
    q0, q1 = np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.3, 0.3])
    q = q0 + y * (q1 - q0)
    want = metrics.step_metrics(t, q, q0, q1, 0.5)
    sums = metrics.new_sums(3, (q0, q1, 0.5))
    for k in range(len(t)):
        metrics.accumulate(sums, t[k], q[k], q1, np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, 50.0))
    got = metrics.finish_sums(sums, 0.01)
    for key in metrics.STEP:
        assert got[key] == want[key], key
    assert want["rise_time_s"][1] is None and want["settling_time_s"][1] is None and want["rise_time_s"][2] is None
    assert want["settling_time_s"][0] > 0 and want["overshoot_pct"][0] > 0


def test_inverse_mass_norm_equals_numpys_norm_of_the_inverse():
    """The per-tick phi rule's ||M0^-1||_2 (closed form for three joints, LAPACK otherwise) against
    numpy's 2-norm of the inverse.  On what the law sees, the beliefs' M0 at random states (the
    corrected and PUMA ones symmetric, the as-printed one not), to 1e-11; on random matrices with
    condition numbers up to ~1e6 the closed form keeps five digits (a cubic's roots lose digits as
    they cluster), which is more than a stability rule with a margin of 1 needs."""
    from afismc.controllers.phi_rule import inverse_mass_norm
    from afismc.sim.plant import PlantOptions
    rng = np.random.default_rng(5)

    def work(n):                                  # G, one row's eigenvector, a work vector
        return np.zeros((n + 2, n))

    def worst(mats):
        z = np.zeros((2, len(mats[0]), len(mats[0])))
        rel = [abs(inverse_mass_norm(M[None], 0, len(M), 0.0, work(len(M)), z.copy())
                   / np.linalg.norm(np.linalg.inv(M), 2)
                   - 1) for M in mats]
        return max(rel)
    puma = PlantOptions(model="puma560", weld=("j4", "j5", "j6"), weld_rad=(0.0, 0.0, 0.0))
    for belief in (make_belief("planar3", "corrected"), make_belief("planar3", "as_printed"),
                   make_belief(puma, "no_friction")):
        assert worst(belief.mass_matrix(rng.uniform(-np.pi, np.pi, (500, 3)))) <= 1e-11
    A = rng.normal(size=(500, 3, 3))
    assert worst(A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(3)) <= 1e-4      # symmetric, ill-conditioned
    assert worst(A) <= 1e-4                                                   # not symmetric
    assert worst([np.diag([2.0, 0.5, 3.0]), np.eye(3), np.diag([4.0, 4.0, 1e-3])]) <= 1e-15
    assert worst(rng.normal(size=(50, 4, 4)) + 4 * np.eye(4)) <= 5e-9         # four joints: inverse iteration


def test_the_certified_inverse_iteration_is_within_its_tolerance_or_says_it_is_not():
    """phi_rule.smallest_eigenvalue_certified: the smallest eigenvalue of M0^T M0 to EIG_REL_TOL
    (relative) or -1 (then the law asks LAPACK), never a wrong value it calls certified: random SPD
    matrices (clustered, ill-conditioned, from a flat start and warm), and along a run's own M0 on
    the six-joint PUMA, warm-started from the last tick, where it must certify nearly every tick."""
    from afismc.controllers.phi_rule import EIG_REL_TOL, smallest_eigenvalue_certified

    rng = np.random.default_rng(3)

    def check(G, v):
        n = len(G)
        lam = smallest_eigenvalue_certified(G, n, np.zeros((n, n)), np.zeros((n, n)), v[None], 0, np.zeros(n),
                                            EIG_REL_TOL)
        true = np.linalg.eigvalsh(G)[0]
        assert lam == -1.0 or abs(lam / true - 1) <= EIG_REL_TOL * (1 + 1e-6), (lam, true)
        return lam != -1.0
    certified = 0
    for n in (2, 4, 6, 7):
        for scale in (1e-6, 1e-3, 1.0):
            Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
            vals = np.sort(rng.uniform(scale, 1.0, n))
            vals[1] = vals[0] * (1 + 1e-9)                          # a cluster at the bottom
            G = (Q * vals) @ Q.T
            certified += check(G, np.zeros(n))
            certified += check(G, Q[:, -1].copy())                  # started from the largest one
    assert certified >= 12
    mats = make_belief("puma560", "nominal").mass_matrix(
        np.array([0.1, -0.7, 1.5, 0.0, 0.3, 0.0]) + 0.3 * np.sin(np.linspace(0, 3, 400))[:, None])
    v, ok = np.zeros(6), 0
    for M in mats:
        ok += check(M.T @ M, v)
    assert ok >= 0.99 * len(mats)
    # the UR5e's M0 (its two smallest eigenvalues 3 % apart), on M0 itself as the law has it for a
    # symmetric M0: warm-started from the last tick, shifted, certified nearly every tick
    from afismc.robots import make_belief as belief_of
    from afismc.sim.plant import PlantOptions
    ur5e = belief_of(PlantOptions(mjcf=str(Path(__file__).resolve().parent.parent / "models" / "menagerie_ur5e"
                                            / "ur5e.xml")), "mujoco")
    q = np.array([0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]) + 0.2 * np.sin(np.linspace(0, 6, 2000))[:, None]
    mats = ur5e.mass_matrix(q)
    gaps = np.diff(np.linalg.eigvalsh(mats)[:, :2], axis=1)[:, 0] / np.linalg.eigvalsh(mats)[:, 0]
    assert gaps.max() < 0.05
    v, ok = np.zeros(6), 0
    for M in mats:
        if check(M, v):
            ok += 1
        else:                                               # as the law does: LAPACK's, and a new start
            vals, vecs = np.linalg.eigh(M)
            v[:] = vals[0] * vecs[:, 0]
    assert ok >= 0.99 * len(mats)


def test_the_peer_gives_the_compiled_ticks_torques():
    """The benchmark's peer (a Python loop over mj_step with scikit-fuzzy and the analytic model in
    numpy, afismc/apps/peer.py) and the compiled tick give the same torques, so the bench times one law."""
    from afismc.apps.peer import peer_run
    from afismc.experiment import load_experiment

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "ramp.toml")
    case = dataclasses.replace(next(c for c in exp.cases if c.controller == "afismc"), duration_s=0.03)
    tau, _ = peer_run(case, 25)
    assert np.abs(tau - run_case(case).signals["tau_cmd_nm"][:25]).max() <= 1e-6
    with pytest.raises(ValueError, match="default reading"):
        peer_run(dataclasses.replace(case, controller="ismc"), 1)


def test_the_numpy_ismc_peers_give_the_compiled_ticks_torques():
    """The bench's realistic peers (numpy ISMC in a Python loop over mj_step, the belief analytic or
    from MuJoCo) compute afismc's ISMC, so their ratio compares one law; the continuous-time peers
    reach the same angles within their own discretisation."""
    from afismc.apps import peer
    from afismc.experiment import load_experiment

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "ramp.toml")
    case = dataclasses.replace(next(c for c in exp.cases if c.controller == "ismc"), duration_s=0.03)
    ref = run_case(case)
    for belief in ("analytic", "mujoco"):
        tau, _ = peer.numpy_ismc_run(case, 30, belief)
        assert np.abs(tau - ref.signals["tau_cmd_nm"]).max() <= 1e-9, belief
    x, _ = peer.solve_ivp_run(case, 0.03)
    assert np.abs(x[:3] - ref.signals["q_rad"][-1]).max() <= 1e-4
    with pytest.raises(ValueError, match="default reading"):
        peer.numpy_ismc_run(dataclasses.replace(case, controller="afismc"), 1)


def test_the_benchs_replay_is_the_tracked_runs_own_physics():
    """The per-robot denominator replays the run's own torques through mujoco.rollout: it must
    reach the run's final state bit for bit (else it would time other physics)."""
    from afismc.apps import bench

    plant, belief, q0 = bench.ROBOT_CASES["menagerie_ur5e"]
    case = bench._robot_case(plant, belief, q0, 0.05)
    r = bench.tick_and_replay(case, 1)
    assert r["replay_matches"] and r["ticks"] == 50 and r["ratio_to_mj_step"] > 1.0


def test_the_monte_carlos_rollout_denominator_steps_with_mujocos_callbacks_off(monkeypatch):
    """mujoco.rollout, the Monte Carlo's physics-only denominator, runs with MuJoCo's global
    callbacks unset, as afismc's own stepping does (the bindings' profiling timer, mjcb_time,
    halved the denominator's speed), and they are back afterwards."""
    from mujoco import rollout

    from afismc.apps import bench
    from afismc.robots.mjc import callback_addresses

    before = callback_addresses()
    seen = []
    real = rollout.rollout

    def spy(*args, **kwargs):
        seen.append(callback_addresses())
        return real(*args, **kwargs)

    monkeypatch.setattr(rollout, "rollout", spy)
    r = bench.rollout_throughput(2, 1)
    assert len(seen) == 2 and all(v is None for s in seen for v in s.values()) and r["steps_per_s"] > 0
    assert callback_addresses() == before


def test_the_phi_rules_cholesky_screen_never_skips_a_binding_norm():
    """``surely_below`` lets the law skip LAPACK only when ||M0^-1|| is at most the bound: checked
    against numpy's norm on the full PUMA's M0 and on random (also unsymmetric, ill-conditioned)
    matrices, with bounds drawn around each true norm (within 1e-9 of it too); and it does skip
    where the norm is clearly below (else it would save nothing).  The law's inverse_mass_norm
    returns 0.0 exactly where the screen holds, else the norm."""
    from afismc.controllers.phi_rule import inverse_mass_norm, surely_below

    def screen(M, bound):
        n = len(M)
        return surely_below(M.T @ M, n, bound, np.zeros((n, n)))
    rng = np.random.default_rng(11)
    mats = [make_belief("puma560", "nominal").mass_matrix(rng.uniform(-np.pi, np.pi, (300, 6)))]
    A = rng.normal(size=(300, 6, 6))
    mats += [A, A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(6), A[:, :4, :4], A[:, :2, :2]]
    skipped = checked = 0
    for batch in mats:
        for M in batch:
            n = len(M)
            true = np.linalg.norm(np.linalg.inv(M), 2)
            for factor in (0.5, 0.999, 1 - 1e-9, 1.0, 1 + 1e-9, 1.001, 2.0, 1e3):
                ok = screen(M, true * factor)
                checked += 1
                assert not ok or factor >= 1.0, (n, factor)    # never "below" a bound the norm exceeds
                skipped += ok
                if factor >= 1.001 and batch is mats[0]:
                    assert ok, (n, factor, true)          # the PUMA's M0, a clear margin: proved
    assert screen(mats[0][0], np.inf) and not screen(mats[0][0], 0.0)
    M, z = mats[0][0], np.zeros((2, 6, 6))
    true = np.linalg.norm(np.linalg.inv(M), 2)
    assert inverse_mass_norm(M[None], 0, 6, 2 * true, np.zeros((8, 6)), z.copy()) == 0.0
    assert inverse_mass_norm(M[None], 0, 6, 0.5 * true, np.zeros((8, 6)), z.copy()) == pytest.approx(
        true, rel=1e-8)
    assert skipped >= 0.9 * checked * 3 / 8                # of the three factors >= 1.001 of eight


def test_the_per_joint_rule_keeps_the_switching_loop_stable_and_widens_only_what_it_must():
    """afismc.controllers.phi_rule, per_joint: on random mass matrices of arms with a light wrist
    (six joints), the chosen phi keeps the loop's spectral radius rho(dt M0^-1 D) at or below p_max
    (the stability condition); the compiled row sums equal numpy's inverse; and the rule never
    raises the layers more than the uniform one (by the sum of log ratios), while on these arms it
    leaves the heavy joints' layers narrower."""
    from afismc.controllers import phi_rule

    rng = np.random.default_rng(7)
    dt, p_max, slope = 0.001, 1.0, 1.7
    gamma = np.array([20.0, 20.0, 20.0, 4.0, 4.0, 4.0])
    phi0 = np.full(6, 0.25)
    rate = dt * gamma * slope / p_max
    narrower = 0
    for _ in range(200):
        a = rng.normal(size=(6, 6))
        scale = np.array([3.0, 2.0, 1.5, 0.05, 0.03, 0.01])          # kg m^2: a light wrist
        M = np.sqrt(scale)[:, None] * (a @ a.T / 6 + np.eye(6)) * np.sqrt(scale)[None, :]
        phi = phi_rule.boundary_layers(M[None], phi0, rate, phi_rule.RULE_PER_JOINT)[0]
        uniform = phi_rule.boundary_layers(M[None], phi0, rate, phi_rule.RULE_UNIFORM)[0]
        A = dt * np.linalg.inv(M) * (gamma * slope / phi)[None, :]
        assert np.abs(np.linalg.eigvals(A)).max() <= p_max * (1 + 1e-9)
        assert np.log(phi / phi0).sum() <= np.log(uniform / phi0).sum() + 1e-12
        narrower += bool((phi[:3] < uniform[:3]).all())
        out = np.empty(6)
        phi_rule.inverse_row_sums(M[None], 0, 6, np.empty((6, 12)), out)
        assert np.allclose(out, np.abs(np.linalg.inv(M)).sum(axis=1), rtol=1e-10)
    assert narrower >= 150
    # where the uniform rule raises nothing, the per-joint rule is it, bit for bit
    M = np.diag([2.0, 1.0, 0.5])[None]
    small = np.full(3, 1e-3)
    assert np.array_equal(phi_rule.boundary_layers(M, np.full(3, 0.25), small, phi_rule.RULE_PER_JOINT),
                          phi_rule.boundary_layers(M, np.full(3, 0.25), small, phi_rule.RULE_UNIFORM))


def test_on_a_light_wrist_arm_the_per_joint_rule_keeps_the_heavy_joints_layers(tmp_path):
    """The planar arm with its third link 50x lighter (an MJCF written here, believed by MuJoCo's
    own model of it): the uniform rule widens every joint's layer to the wrist's, the per-joint
    rule only the wrist's, and under +20 % ISMC tracks better with it."""
    from afismc.shipped import models_dir
    from afismc.signals import PHI, ctrl
    from afismc.sim.simulate import run_case

    text = (models_dir() / "planar3.xml").read_text()
    head, tail = text.rsplit('<inertial pos="0.1 0 0" mass="1" diaginertia="0.3 0.5 0.3"/>', 1)
    (tmp_path / "light.xml").write_text(head + '<inertial pos="0.1 0 0" mass="0.02" diaginertia="0.006 0.01 0.006"/>'
                                        + tail)
    got = {}
    for rule in ("discrete_stability", "per_joint"):
        case = case_from_dict({}, {"name": rule, "controller": "ismc", "belief": "mujoco", "duration_s": 1.0,
                                   "plant": {"mjcf": str(tmp_path / "light.xml"), "tool_site": "tip"},
                                   "uncertainty": {"param_delta": 0.2, "input_gain_error": -0.2},
                                   "reference": {"kind": "sine", "amplitude_rad": [0.2], "frequency_hz": [0.5]},
                                   "controller_params": {"phi_rule": rule}})
        r = run_case(case)
        got[rule] = (np.median(r.signals[ctrl(PHI)], axis=0), r.metrics["rms_rad"])
    (uniform, rms_u), (rows, rms_r) = got["discrete_stability"], got["per_joint"]
    assert (uniform > 2 * 0.25).all()                              # the wrist's inverse mass widens all
    assert np.allclose(rows[:2], 0.25) and rows[2] > 0.25          # only the wrist's own layer
    assert rms_r < rms_u


def test_afismc_with_a_state_gone_nan_is_its_numpy_form():
    """A NaN speed of one joint: the compiled AFISMC law and its numpy form give the same gains
    (FIS-2's outputs 0 there, fuzzy.nan_outputs_zero, not the kernel's own value for a NaN second
    input), torques and signals (to 1e-12, as the battery above), NaN where they are NaN."""
    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, LIMIT)
    fast, slow = make_controller("afismc", {}, ctx), make_controller("afismc", {}, ctx)
    fast.reset(2)
    slow.reset(2)
    rng = np.random.default_rng(4)
    for k in range(5):
        q, dq = rng.normal(0, 1, (2, 2, 3))
        if k >= 2:
            dq[1, 1] = np.nan                      # de not a number: FIS-2's second input
        qd, dqd, ddqd = q - 0.01, dq - 0.1, rng.normal(0, 1, (2, 3))
        a, b = fast(q, dq, qd, dqd, ddqd), slow.law_numpy(q, dq, qd, dqd, ddqd)
        for x, y, what in [(a, b, "tau")] + [(fast.signals[s], slow.signals[s], s) for s in fast.SIGNALS]:
            assert np.array_equal(np.isnan(x), np.isnan(y)), (k, what)    # NaN in the same places
            ok = ~np.isnan(x)
            assert np.abs(x[ok] - y[ok]).max() <= 1e-12 * max(1.0, np.abs(y[ok]).max()), (k, what)
    assert np.isfinite(fast.signals["kp"][1, 1]) and np.isnan(a[1]).any() and np.isfinite(a[0]).all()
    from afismc.controllers.schedule import scheduled_gain

    raw = make_controller("afismc", {"gain_filter": "none"}, ctx)         # the gains straight from FIS-2
    raw.reset(1)
    raw(q[1:], dq[1:], qd[1:], dqd[1:], ddqd[1:])
    c, pt = raw.config, raw.params_tuple
    zero = scheduled_gain(pt.kp0_per_s, c.spread_kp, np.zeros(3), c.universe.lo, c.universe.hi)
    assert raw.signals["kp"][0, 1] == zero[1] and raw.signals["kp"][0, 0] != zero[0]
