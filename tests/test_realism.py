"""The loop's unmodeled dynamics (afismc.sim.realism) held to their closed forms: a d-step delay
shifts the command by d steps, the lag is the exact first-order response, the slew limit bounds
each step, the encoder and the velocity estimators are their numpy definitions; the compiled and
the Python tick agree bit for bit; and what they do to the thesis's laws (AFISMC limit-cycles at
2 ms of delay, ISMC does not)."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from afismc.errors import ConfigError
from afismc.signals import DQ_RAD_S, Q_RAD, TAU_APPLIED_NM, TAU_CMD_NM
from afismc.sim import realism
from afismc.sim.case import case_from_dict
from afismc.sim.simulate import run_case

FAST_CIRCLE = {"kind": "circle", "period_s": 2.0, "radius_m": 0.08, "center_m": [0.3, 0.1]}


def _case(**over):
    base = {"name": "loop", "controller": "ismc", "duration_s": 0.3, "reference": FAST_CIRCLE,
            "start": "at_rest_on_reference", "uncertainty": {"input_gain_error": -0.2}}
    return case_from_dict({}, base | over)


def test_the_defaults_are_the_ideal_loop():
    lp = realism.loop_params(realism.ActuatorConfig(), realism.SensorConfig(), 0.001, 0.001)
    assert lp.plain and lp.q_resolution_rad == 0.0 and lp.velocity_mode == 0


@pytest.mark.parametrize("period_s, delay_s, shift", [(0.001, 0.003, 3), (0.002, 0.001, 1), (0.002, 0.004, 2)])
def test_a_delay_shifts_the_command_by_its_steps(period_s, delay_s, shift):
    """tau_applied(k), the torque over tick k's first physics step, is 0.8 x the command issued
    ``delay / h`` physics steps earlier: tick floor((k S - D) / S); zero before the first."""
    r = run_case(_case(control_period_s=period_s, actuator={"delay_s": delay_s}))
    cmd, applied = r.signals[TAU_CMD_NM], r.signals[TAU_APPLIED_NM]
    assert np.array_equal(applied[shift:], 0.8 * cmd[:-shift]) and not applied[:shift].any()


def test_the_lag_is_the_exact_first_order_response():
    T, h = 0.01, 0.001
    r = run_case(_case(actuator={"time_constant_s": T}))
    u, y = 0.8 * r.signals[TAU_CMD_NM], r.signals[TAU_APPLIED_NM]
    b = 1.0 - math.exp(-h / T)
    expect, prev = np.empty_like(u), np.zeros(u.shape[1])
    for k in range(len(u)):
        prev = prev + b * (u[k] - prev)
        expect[k] = prev
    assert np.array_equal(y, expect)
    # and the filter itself: a unit step held over every step gives 1 - exp(-(j + 1) h / T)
    lp = realism.loop_params(realism.ActuatorConfig(time_constant_s=T), realism.SensorConfig(), h, h)
    ls = realism.loop_state(lp, 1, 1)
    out = []
    for j in range(50):
        ls.ring[j % ls.ring.shape[0]] = 1.0
        out.append(realism.motor_output(lp, ls, j, 1)[0])
    assert np.allclose(out, 1.0 - np.exp(-(np.arange(50) + 1) * h / T), rtol=0, atol=1e-14)


def test_the_slew_limit_bounds_every_step():
    rate = 2000.0
    r = run_case(_case(actuator={"rate_limit_nm_per_s": rate}))
    u, y = 0.8 * r.signals[TAU_CMD_NM], r.signals[TAU_APPLIED_NM]
    step = rate * 0.001
    expect, prev = np.empty_like(u), np.zeros(u.shape[1])
    for k in range(len(u)):
        prev = np.clip(u[k], prev - step, prev + step)
        expect[k] = prev
    assert np.array_equal(y, expect) and np.abs(np.diff(y, axis=0)).max() <= step * (1 + 1e-12)
    assert (np.abs(np.diff(y, axis=0)) >= step * (1 - 1e-12)).any()       # it binds here


LAW = textwrap.dedent('''
    import numpy as np

    class Seen:
        """The belief's gravity plus a PD, recording the q and dq it is given."""
        PARAMS = {}
        SIGNALS = {"q_seen": "rad", "dq_seen": "rad/s"}

        def __init__(self, params, context):
            self.belief = context.belief

        def reset(self, batch):
            self.signals = {}

        def __call__(self, q, dq, q_d, dq_d, ddq_d):
            self.signals["q_seen"], self.signals["dq_seen"] = q.copy(), dq.copy()
            return self.belief.gravity(q) - 400.0 * (q - q_d) - 40.0 * (dq - dq_d)
''')


@pytest.mark.parametrize("velocity", ["difference", "filtered"])
def test_the_encoder_and_the_velocity_estimate_are_their_numpy_definitions(tmp_path, velocity):
    (tmp_path / "laws.py").write_text(LAW)
    counts, fc, dt = 4096, 150.0, 0.001
    case = case_from_dict({}, {"name": "seen", "controller": f"{tmp_path / 'laws.py'}:Seen", "duration_s": 0.2,
                               "reference": FAST_CIRCLE, "sensor": {"counts_per_rev": counts, "velocity": velocity,
                                                                    "velocity_cutoff_hz": fc}})
    with pytest.warns(Warning):
        r = run_case(case)
    s = r.signals
    res = 2 * np.pi / counts
    q_m = res * np.floor(s[Q_RAD] / res + 0.5)
    assert np.array_equal(s["ctrl_q_seen"], q_m) and np.abs(q_m - s[Q_RAD]).max() <= res / 2
    v = np.vstack([np.zeros((1, q_m.shape[1])), np.diff(q_m, axis=0) / dt])
    if velocity == "filtered":
        a, w = 1 - math.exp(-2 * math.pi * fc * dt), np.zeros(q_m.shape[1])
        for k in range(len(v)):
            w = w + a * (v[k] - w)
            v[k] = w
    assert np.allclose(s["ctrl_dq_seen"], v, rtol=0, atol=1e-9)
    assert not np.array_equal(s["ctrl_dq_seen"], s[DQ_RAD_S])


@pytest.mark.parametrize("controller", ["afismc", "ismc", "ctc"])
def test_the_compiled_tick_equals_the_python_tick_with_every_element_on(controller):
    case = _case(controller=controller, control_period_s=0.002, plant={"timestep_s": 0.001},
                 actuator={"delay_s": 0.003, "time_constant_s": 0.005, "rate_limit_nm_per_s": 5e3},
                 sensor={"counts_per_rev": 65536, "velocity": "filtered"},
                 uncertainty={"input_gain_error": -0.2, "noise_q_rad": 1e-5})
    a, b = run_case(case), run_case(case, engine="python")
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k], equal_nan=True), k
    assert a.metrics == b.metrics


def test_a_delay_off_the_physics_grid_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"actuator.delay_s = 0.0015 is 1.5 physics steps"):
        run_case(_case(actuator={"delay_s": 0.0015}))


def test_two_ms_of_delay_make_afismc_limit_cycle_while_ismc_stays_calm():
    """The switching loop with a d-tick delay is stable only for p < 2 sin(pi / (2 (2d + 1))):
    0.618 at d = 2, which AFISMC's steeper FIS-1 exceeds on this fast circle from rest and ISMC
    does not.  Torque variation (chattering, N m/s) with 2 ms of transport delay, 4 s."""
    def chattering(controller, delay_s):
        r = run_case(_case(controller=controller, duration_s=4.0, uncertainty={}, actuator={"delay_s": delay_s}))
        return r.metrics["chattering_nm_per_s"]
    afismc, ismc = chattering("afismc", 0.002), chattering("ismc", 0.002)
    assert afismc > 10 * ismc
    assert chattering("afismc", 0.0) < 2 * ismc                              # the ideal loop: both calm


@pytest.mark.parametrize("d", [0, 1, 2, 3, 5])
def test_the_delayed_loops_limit_is_where_its_roots_leave_the_unit_circle(d):
    """s(k+1) = s(k) - p s(k-d): z^(d+1) - z^d + p has every root inside the unit circle just below
    the rule's limit 2 sin(pi / (2 (2d + 1))) and one outside just above it."""
    from afismc.controllers.phi_rule import delay_limit

    def largest_root(p):
        return np.abs(np.roots([1.0, -1.0] + [0.0] * (d - 1) + [p] if d else [1.0, -1.0 + p])).max()
    limit = delay_limit(d)
    assert largest_root(limit * (1 - 1e-6)) < 1.0 < largest_root(limit * (1 + 1e-6))
    assert limit == pytest.approx([2.0, 1.0, 0.6180339887, 0.4450418679, None, 0.2846296766][d] or limit)


def test_a_believed_delay_calms_both_laws():
    """The plant's 2 ms delay declared to the controllers (controller_params.believed_delay_s): the
    phi rule keeps the loop product below the delayed loop's limit, and AFISMC's torque variation
    falls back to ISMC's level; without delay the rule is today's, bit for bit."""
    def run(controller, believed_s):
        return run_case(_case(controller=controller, duration_s=4.0, uncertainty={}, actuator={"delay_s": 0.002},
                              controller_params={"believed_delay_s": believed_s})).metrics
    ismc = run("ismc", 0.0)["chattering_nm_per_s"]
    calmed = {law: run(law, 0.002)["chattering_nm_per_s"] for law in ("afismc", "ismc")}
    assert calmed["afismc"] < 1.5 * ismc and calmed["ismc"] < 1.5 * ismc
    plain = run_case(_case(controller="afismc", controller_params={"believed_delay_s": 0.0}))
    assert plain.metrics == run_case(_case(controller="afismc")).metrics
