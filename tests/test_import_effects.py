"""Importing afismc, and running a case, changes nothing in the caller's process: matplotlib's
backend, MuJoCo's global callbacks (a user's ``mjcb_control`` keeps firing) and its profiling
timer (off only while afismc steps its own plants)."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import matplotlib
matplotlib.use("svg")
import mujoco
import numpy as np
model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><joint type="hinge"/>'
                                       '<geom size="0.1" mass="1"/></body></worldbody></mujoco>')
data = mujoco.MjData(model)
fired = []
mujoco.set_mjcb_control(lambda m, d: fired.append(d.time))
from afismc.robots import mjc
before = mjc.callback_addresses()
assert before["mjcb_time"] is not None and before["mjcb_control"] is not None

import pkgutil, importlib, afismc
for mod in pkgutil.walk_packages(afismc.__path__, "afismc."):
    importlib.import_module(mod.name)

mujoco.mj_step(model, data)
assert mjc.callback_addresses() == before
assert len(fired) == 1, f"a user's mjcb_control stopped firing after importing afismc: {fired}"
assert matplotlib.get_backend().lower() == "svg", matplotlib.get_backend()

from afismc.sim.case import case_from_dict
from afismc.sim.simulate import run_case
r = run_case(case_from_dict({}, {"name": "x", "controller": "ismc", "duration_s": 0.01}))
assert r.metrics["rms_rad"] >= 0
assert mjc.callback_addresses() == before, "MuJoCo's callbacks were not restored"
assert len(fired) == 1, "the user's mjcb_control fired on afismc's plant"
mujoco.mj_step(model, data)
assert len(fired) == 2
import matplotlib.pyplot as plt
assert plt.get_fignums() == [], "afismc left figures registered with pyplot"
assert matplotlib.get_backend().lower() == "svg", matplotlib.get_backend()
print("ok")
"""


def test_import_and_run_leave_the_callers_process_alone(tmp_path):
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, capture_output=True, text=True,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)} | _keep())
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stdout + proc.stderr


def test_the_callbacks_are_off_only_inside_the_block():
    from afismc.robots import mjc

    before = mjc.callback_addresses()
    off = dict.fromkeys(mjc.CALLBACKS)
    with mjc.callbacks_off():
        assert mjc.callback_addresses() == off
        with mjc.callbacks_off():                 # nested (a batch's threads overlap)
            assert mjc.callback_addresses() == off
        assert mjc.callback_addresses() == off
    assert mjc.callback_addresses() == before


def _keep() -> dict:
    import os
    return {k: v for k, v in os.environ.items() if k.startswith(("NUMBA_", "XDG_")) or k == "PYTHONPATH"}


def test_mujocos_warnings_go_to_the_log_not_to_a_file_in_the_working_folder(tmp_path, caplog):
    """A plant that diverges (a NaN torque: MuJoCo's BADCTRL warning) and a compiled run that
    diverges (BADQACC) leave no MUJOCO_LOG.TXT in the working folder (MuJoCo's default handler
    appends one there and prints on stdout); the warning reaches the ``afismc`` logger, and the
    caller's own warning handler is back afterwards."""
    import logging
    import os

    import mujoco
    import numpy as np
    import pytest

    from afismc.sim.case import case_from_dict
    from afismc.sim.plant import DivergenceError, Plant, PlantOptions
    from afismc.sim.simulate import run_case

    mine: list[str] = []
    mujoco.set_mju_user_warning(mine.append)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        with caplog.at_level(logging.INFO, logger="afismc"):
            plant = Plant(PlantOptions(), 0.001)
            plant.reset(np.zeros(3))
            with pytest.raises(DivergenceError, match="BADCTRL"):
                plant.step(np.full(3, np.nan))
            case = case_from_dict({}, {"name": "d", "controller": "ctc", "duration_s": 20.0, "control_period_s": 0.1,
                                       "controller_params": {"kp_per_s2": [1e6], "kd_per_s": [0.0]},
                                       "plant": {"max_joint_speed_rad_s": 1e12, "timestep_s": 0.1},
                                       "reference": {"kind": "step", "height_rad": [1.0]}})
            assert "BADQACC" in (run_case(case).error or "")
        assert mujoco.get_mju_user_warning() is mine.append or mujoco.get_mju_user_warning() == mine.append
    finally:
        os.chdir(cwd)
        mujoco.set_mju_user_warning(None)
    assert list(tmp_path.iterdir()) == []
    assert any("MuJoCo: Nan, Inf or huge value in CTRL" in r.getMessage() for r in caplog.records)
    assert mine == []                                    # afismc's own steps did not call the user's
