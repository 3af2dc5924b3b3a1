"""A study's fingerprint holds the contents of the user's files it names (issue 30, item 1): the
arm's MJCF with what it includes, and the law's file.  Edited after a study ran, a resume or a
growth is refused naming the file, never one table of two arms."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from afismc.shipped import models_dir
from afismc.studies.sweep import file_digests

pytestmark = pytest.mark.quick

LAW = '''
import numpy as np


class PD:
    PARAMS = {"kp_nm_per_rad": 300.0}

    def __init__(self, params, context):
        self.kp = params["kp_nm_per_rad"]

    def reset(self, batch):
        self.signals = {}

    def __call__(self, q, dq, q_d, dq_d, ddq_d):
        return -self.kp * (q - q_d) - 20.0 * (dq - dq_d)
'''

STUDY = '''
[montecarlo]
runs = {runs}
seed = 1
[defaults]
duration_s = 0.05
[defaults.plant]
mjcf = "arm/main.xml"
[[cases]]
name = "mine"
controller = "laws.py:PD"
uncertainty = {{ noise_q_rad = 1e-4 }}
'''


@pytest.fixture()
def folder(tmp_path):
    arm = tmp_path / "arm"
    arm.mkdir()
    text = (models_dir() / "planar3.xml").read_text()
    (arm / "main.xml").write_text(text)
    (tmp_path / "laws.py").write_text(LAW)
    (tmp_path / "study.toml").write_text(STUDY.format(runs=2))
    return tmp_path


def _run(folder, *args):
    return subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", "study.toml", "--out", "runs", *args],
                          cwd=folder, capture_output=True, text=True)


@pytest.mark.parametrize("edit", ["arm", pytest.param("law", marks=pytest.mark.slow)])   # (law: make test-long)
def test_a_study_of_edited_files_is_neither_resumed_nor_grown(folder, edit):
    assert _run(folder).returncode == 0
    if edit == "arm":
        p = folder / "arm" / "main.xml"
        p.write_text(p.read_text().replace('mass="1"', 'mass="2"', 1))
    else:
        p = folder / "laws.py"
        p.write_text(p.read_text().replace("20.0 *", "25.0 *"))
    for runs in (2, 4):                                   # a plain resume, then a growth
        (folder / "study.toml").write_text(STUDY.format(runs=runs))
        r = _run(folder)
        assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
        said = r.stdout + r.stderr
        assert str(p) in said and "files" in said, said[-2000:]
    assert _run(folder, "--fresh").returncode == 0        # a fresh table of the edited files


def test_the_digests_cover_includes_and_meshes_but_not_the_shipped_arms(folder):
    from afismc.experiment import load_experiment
    from afismc.robots.mjcf_files import mjcf_files

    (folder / "sub").mkdir()
    (folder / "sub" / "part.xml").write_text('<mujoco><asset><texture name="t" file="wood.png"/></asset></mujoco>')
    main = folder / "m.xml"
    main.write_text('<mujoco><compiler meshdir="meshes" texturedir="tex"/><include file="sub/part.xml"/>'
                    '<asset><mesh name="a" file="a.stl"/></asset></mujoco>')
    assert mjcf_files(main) == [main.resolve(), (folder / "sub" / "part.xml").resolve(),
                                (folder / "meshes" / "a.stl").resolve(), (folder / "tex" / "wood.png").resolve()]
    case = load_experiment(folder / "study.toml").cases[0]
    files = file_digests([case])
    assert set(files) == {str((folder / "arm" / "main.xml").resolve()), str((folder / "laws.py").resolve())}
    assert all(len(d) == 64 for d in files.values())
    shipped = load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "ramp.toml").cases
    assert file_digests(shipped) == {}                      # the shipped arms: no files entry, fingerprints kept
