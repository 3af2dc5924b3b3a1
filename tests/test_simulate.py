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


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_a_recorded_run_computes_its_metrics_once_from_its_arrays(engine):
    """run_case keeps no online sums (the tick skips them), and its metrics are the array form's."""
    from afismc.sim import metrics
    from afismc.sim.case import assemble
    from afismc.sim.results import compute_metrics
    from afismc.sim.simulate import Run

    case = case_from_dict({}, {"name": "c", "controller": "ismc", "duration_s": 0.05}, "t")
    run = Run(assemble(case), record=True, online=False)
    run.advance(run.n_steps, engine)
    assert run.sums.joint.shape[1] == 0 and run.sums.total[metrics.T_TICKS] == 0.0
    online = Run(assemble(case), record=False)
    online.advance(online.n_steps, engine)
    assert online.sums.total[metrics.T_TICKS] == online.n_steps
    res = run_case(case)
    assert res.metrics == compute_metrics(res, np.asarray(res.plant_info["torque_limit_nm"]))
    assert res.metrics["rms_rad"] == pytest.approx(metrics.finish_sums(online.sums, 0.001)["rms_rad"], rel=1e-12)
