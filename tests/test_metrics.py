"""Metrics on signals with known answers."""

import numpy as np
import pytest

from afismc.sim import metrics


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


def test_step_figures_equal_python_controls_step_info():
    """The step metrics of recorded step runs (Fig. 4.24's, ISMC and AFISMC, every joint) against
    python-control's step_info on the same samples, normalised to a unit step: rise time (10-90 %),
    settling time (2 %), overshoot and undershoot, 24 values."""
    from pathlib import Path

    import control

    from afismc.experiment import load_experiment
    from afismc.sim.simulate import run_case

    exp = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "step_compare.toml")
    compared = 0
    for case in exp.cases:
        r = run_case(case)
        q, t = r.signals["q_rad"], r.t_s
        q0, q1 = q[0], r.signals["q_des_rad"][-1]
        for j in range(q.shape[1]):
            y = (q[:, j] - q0[j]) / (q1[j] - q0[j])
            info = control.step_info(y, T=t, yfinal=1.0, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
            for ours, theirs in (("rise_time_s", "RiseTime"), ("settling_time_s", "SettlingTime"),
                                 ("overshoot_pct", "Overshoot"), ("undershoot_pct", "Undershoot")):
                assert np.isclose(r.metrics[ours][j], info[theirs], rtol=1e-9, atol=1e-12), (case.name, j, ours)
                compared += 1
    assert compared == 24
