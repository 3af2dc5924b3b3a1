"""Metrics on signals with known answers."""

import numpy as np
import pytest

from afismc import metrics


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
