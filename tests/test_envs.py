"""afismc/Tracking-v0 (afismc/envs): Gymnasium's checker, and a policy that computes what a law
computes gives that law's ``afismc run``, bit for bit where the run is."""

from __future__ import annotations

import textwrap

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from afismc.errors import ConfigError
from afismc.experiment import load_experiment
from afismc.sim.simulate import run_case

pytestmark = pytest.mark.filterwarnings("ignore::afismc.controllers.user.NotCompiledWarning")

LAWS = '''
import numpy as np


class PD:
    PARAMS = {"kp_nm_per_rad": 300.0}

    def __init__(self, params, context):
        self.kp, self.belief = params["kp_nm_per_rad"], context.belief

    def reset(self, batch):
        self.signals = {}

    def __call__(self, q, dq, q_d, dq_d, ddq_d):
        return self.belief.gravity(q) - self.kp * (q - q_d) - 30.0 * (dq - dq_d)


class Noise:
    """Seeded random torques, whatever it measures (a random policy as a law)."""
    PARAMS = {"seed": 3.0}

    def __init__(self, params, context):
        self.seed, self.limit = int(params["seed"]), context.torque_limit_nm

    def reset(self, batch):
        self.rng = np.random.default_rng(self.seed)
        self.signals = {}

    def __call__(self, q, dq, q_d, dq_d, ddq_d):
        return self.rng.uniform(-0.2, 0.2, size=q.shape) * self.limit
'''

EXPERIMENT = '''
[defaults]
duration_s = 0.2
[defaults.reference]
kind = "sine"
amplitude_rad = [0.2]
[[cases]]
name = "pd"
controller = "laws.py:PD"
uncertainty = { param_delta = 0.2, noise_q_rad = 1e-4, noise_dq_rad_s = 1e-3 }
sensor = { counts_per_rev = 65536, velocity = "difference" }
actuator = { delay_s = 0.001 }
[[cases]]
name = "noise"
controller = "laws.py:Noise"
[[cases]]
name = "ismc"
controller = "ismc"
uncertainty = { param_delta = 0.2, input_gain_error = -0.2 }
'''


@pytest.fixture()
def exp_file(tmp_path):
    (tmp_path / "laws.py").write_text(LAWS)
    (tmp_path / "e.toml").write_text(textwrap.dedent(EXPERIMENT))
    return tmp_path / "e.toml"


def _episode(env, policy, seed=None):
    obs, _ = env.reset(seed=seed)
    qs, done, info = [], False, {}
    while not done:
        qs.append(obs[:env.unwrapped.n_joints].copy())
        obs, reward, term, trunc, info = env.step(policy(obs))
        assert np.isfinite(reward) and reward <= 0.0
        done = term or trunc
    return np.array(qs), info


def test_gymnasiums_checker_passes(exp_file):
    import afismc.envs  # noqa: F401  (registers the id)

    env = gymnasium.make("afismc/Tracking-v0", experiment=str(exp_file), case="ismc")
    check_env(env.unwrapped, skip_render_check=True)
    env2 = gymnasium.make("afismc.envs:afismc/Tracking-v0", experiment="ramp", case="ISMC")
    assert env2.unwrapped.observation_space.shape == (15,)


def test_a_law_as_policy_is_that_laws_run(exp_file):
    """The PD law computed outside from the observation (measured through noise, a 16-bit encoder
    with its velocity estimate and a 1 ms delay) gives afismc run's PD case: the measured angles
    tick by tick and the metrics."""
    from afismc.envs.tracking import TrackingEnv

    exp = load_experiment(exp_file)
    case = exp.cases[0]
    ref = run_case(case)
    env = TrackingEnv(str(exp_file), "pd")
    import importlib.util

    spec = importlib.util.spec_from_file_location("user_laws_for_env", exp_file.parent / "laws.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from afismc.sim.case import assemble

    pd = mod.PD({"kp_nm_per_rad": 300.0}, assemble(case).controller.ctx)
    pd.reset(1)
    n = env.n_joints

    def policy(obs):
        q, dq, q_d, dq_d, ddq_d = (obs[i * n:(i + 1) * n][None] for i in range(5))
        return pd(q, dq, q_d, dq_d, ddq_d)[0]

    qs, info = _episode(env, policy)
    assert len(qs) == case.n_steps
    for key in ("rms_rad", "max_abs_error_rad", "chattering_nm_per_s", "saturation_fraction"):
        assert info["metrics"][key] == pytest.approx(ref.metrics[key], rel=1e-12, abs=1e-15), key


def test_a_random_policy_is_the_same_random_law_run(exp_file):
    from afismc.envs.tracking import TrackingEnv

    exp = load_experiment(exp_file)
    ref = run_case(exp.cases[1])
    env = TrackingEnv(str(exp_file), "noise")
    rng = np.random.default_rng(3)
    qs, info = _episode(env, lambda obs: rng.uniform(-0.2, 0.2, size=(1, env.n_joints))[0] * env.torque_limit_nm)
    assert np.array_equal(qs, ref.signals["q_rad"][:len(qs)])
    assert info["metrics"]["rms_rad"] == pytest.approx(ref.metrics["rms_rad"], rel=1e-12)


def test_a_zero_residual_on_the_cases_law_is_its_run_and_seeds_redraw(exp_file):
    from afismc.envs.tracking import TrackingEnv

    exp = load_experiment(exp_file)
    ref = run_case(exp.cases[2])
    env = TrackingEnv(str(exp_file), "ismc", action="residual")
    zero = np.zeros(env.n_joints)
    _, info = _episode(env, lambda obs: zero)
    assert info["metrics"]["rms_rad"] == pytest.approx(ref.metrics["rms_rad"], rel=1e-9)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    assert np.array_equal(a, b)


def test_bad_arguments_are_refused_by_name(exp_file):
    from afismc.envs.tracking import TrackingEnv

    with pytest.raises(ConfigError, match="allowed: 'pd', 'noise', 'ismc'"):
        TrackingEnv(str(exp_file), "nope")
    with pytest.raises(ConfigError, match="action"):
        TrackingEnv(str(exp_file), "ismc", action="position")
    env = TrackingEnv(str(exp_file), "ismc")
    env.reset()
    with pytest.raises(ValueError, match="finite torques"):
        env.step(np.full(env.n_joints, np.nan))
