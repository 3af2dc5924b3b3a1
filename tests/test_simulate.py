"""Running a case: bit-identical repeats, seeds that matter, divergence keeping what ran."""

import numpy as np
import pytest

from afismc.errors import ConfigError
from afismc.sim.case import case_from_dict
from afismc.sim.simulate import run_case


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
