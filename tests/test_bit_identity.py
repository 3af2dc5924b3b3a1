"""scripts/bit_identity.py's stated tolerances: an expectation covers a difference within its own
bound, whichever of several statements it is, and a per-joint metric's element by its name."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _script():
    spec = importlib.util.spec_from_file_location("bit_identity", ROOT / "scripts" / "bit_identity.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_named_metrics_wider_tolerance_beside_a_wildcard_covers_its_element():
    """The FIS-1 statement (--expect '*:*:1e-8' --expect step_compare:overshoot_pct:1): the
    overshoot of joint 3 went from 2.2e-14 % to 0 (relative 1); the wildcard came first and
    refused it, and '[2]' hid the metric's name, so the documented command exited 1."""
    b = _script()
    stated = [("*", "*", 1e-8), ("step_compare", "overshoot_pct", 1.0)]
    overshoot = "step_compare/AFISM.metrics.overshoot_pct[2]: 2.220446049250313e-14 vs 0.0 (relative 1.0e+00)"
    assert b._expected("step_compare", overshoot, stated)
    assert not b._expected("step_compare", overshoot, stated[:1])               # the wildcard alone: too wide
    assert not b._expected("ramp", overshoot.replace("step_compare", "ramp"), stated)    # another experiment
    assert b._expected("ramp", "ramp/ISMC.metrics.rms_rad: 1.0 vs 1.0000000024 (relative 2.4e-09)", stated)
    assert not b._expected("ramp", "ramp/ISMC.metrics.rms_rad: 1.0 vs 1.1 (relative 9.1e-02)", stated)
    assert not b._expected("ramp", "ramp/ISMC.npz q_rad: shape (3,) vs (4,)", stated)    # not a number: never
