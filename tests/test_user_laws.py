"""Bring your own law: a numpy class in the user's own folder, run through the CLI (a run, a sweep
with claims, tuning), a module and an entry point, the declared tunables, and the refusals."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from afismc.controllers import controller_class, controller_config, make_controller
from afismc.controllers.base import Context
from afismc.controllers.user import NotCompiledWarning
from afismc.errors import ConfigError
from afismc.robots import make_belief
from afismc.studies.tuning import search_space

LAW = '''
import numpy as np


class PDGravity:
    """tau = g0(q) - Kp e - Kd de."""
    PARAMS = {"kp_nm_per_rad": 300.0, "kd_nm_s_per_rad": [20.0]}
    TUNABLE = {"kp_nm_per_rad": "gain", "kd_nm_s_per_rad": (1.0, 100.0, "log")}
    SIGNALS = {"gravity_nm": "N m"}

    def __init__(self, params, context):
        self.kp, self.kd, self.belief = params["kp_nm_per_rad"], params["kd_nm_s_per_rad"], context.belief

    def reset(self, batch):
        self.signals = {}

    def __call__(self, q, dq, q_d, dq_d, ddq_d):
        g = self.belief.gravity(q)
        self.signals["gravity_nm"] = g
        return g - self.kp * (q - q_d) - self.kd * (dq - dq_d)
'''

EXPERIMENT = '''description = "my law against ISMC"
[defaults]
duration_s = 0.5
[defaults.reference]
kind = "sine"
amplitude_rad = [0.2]
[[cases]]
name = "mine"
controller = "laws.py:PDGravity"
controller_params = {kp_nm_per_rad = 400.0}
[[cases]]
name = "ismc"
controller = "ismc"
[tuning]
cases = ["mine"]
budget = 5
duration_s = 0.3
sampler = "random"
reference = {kind = "step", height_rad = [0.1]}
'''

SWEEP = '''description = "my law in a sweep, with claims"
[defaults]
duration_s = 0.3
[[cases]]
name = "base"
controller = "ismc"
[[sweep.axes]]
name = "controller"
[[sweep.axes.levels]]
label = "ISMC"
controller = "ismc"
[[sweep.axes.levels]]
label = "MINE"
controller = "laws.py:PDGravity"
[[sweep.axes]]
name = "reference"
[[sweep.axes.levels]]
label = "ramp"
reference = {kind = "ramp", rate_rad_s = [0.1]}
[[sweep.axes.levels]]
label = "sine"
reference = {kind = "sine", amplitude_rad = [0.1]}
[claims]
axis = "controller"
subject = "MINE"
baseline = "ISMC"
'''


def _cli(folder: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afismc.apps.cli", *args], cwd=folder, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture()
def folder(tmp_path) -> Path:
    (tmp_path / "laws.py").write_text(LAW)
    (tmp_path / "mine.toml").write_text(EXPERIMENT)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    return tmp_path


def test_a_numpy_law_runs_and_tunes_through_the_cli(folder):
    r = _cli(folder, "run", "mine.toml", "--out", "runs")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "a numpy law, not compiled" in r.stderr
    summary = json.loads((folder / "runs" / "mine" / "summary.json").read_text())
    mine = next(c for c in summary["cases"] if c["name"] == "mine")
    assert mine["ok"] and 0 < mine["metrics"]["rms_rad"] < 0.05
    data = np.load(folder / "runs" / "mine" / "mine.npz")
    q = data["q_rad"]
    np.testing.assert_allclose(data["ctrl_gravity_nm"], make_belief("planar3", "corrected").gravity(q), atol=1e-6)
    assert (folder / "runs" / "mine" / "mine.png").stat().st_size > 10_000
    t = _cli(folder, "tune", "mine.toml", "--out", "runs")
    assert t.returncode == 0, t.stderr[-3000:]
    tuned = json.loads((folder / "runs" / "mine" / "tuning.json").read_text())["results"][0]
    assert set(tuned["tuned"]) == {"kp_nm_per_rad", "kd_nm_s_per_rad"}
    assert len(set(tuned["trace"])) > 1                     # the trials differ: something was tuned


def test_a_numpy_law_runs_in_a_sweep_with_claims(folder):
    r = _cli(folder, "run", "sweep.toml", "--out", "runs")
    assert r.returncode == 0, r.stderr[-3000:]
    claims = json.loads((folder / "runs" / "sweep" / "claims.json").read_text())
    assert claims["config"]["subject"] == "MINE" and claims["counts"]["cells"] == 2
    v = claims["counts"]["verdict"]["MINE vs ISMC"]
    assert claims["counts"]["fair"] == 2 and claims["counts"]["at_or_below"] == 0   # PD + gravity loses to ISMC
    assert v["wins"] == 0 and v["losses"] >= 1 and v["ties"] + v["losses"] == 2 and v["groups"] == 2
    assert "MINE vs ISMC: wins / ties / losses" in r.stdout


def test_a_study_of_a_numpy_law_is_viewed_and_labelled_by_its_file_and_class(folder):
    """``afismc view`` of a study whose cells name a numpy law read the plan back (it exited 2:
    "unknown key 'controller_params.law'"); a grid's level of a law is labelled ``laws.py:Class``,
    not its absolute path (three cells of one folder were indistinguishable in the legend)."""
    (folder / "grid.toml").write_text(
        'description = "a grid of laws"\n[defaults]\nduration_s = 0.2\n[[cases]]\nname = "base"\n'
        'controller = "ismc"\nreference = {kind = "sine", amplitude_rad = [0.1]}\n[sweep.grid]\n'
        'controller = ["laws.py:PDGravity", "ismc"]\n'
        '"reference.amplitude_rad" = [[0.1], [0.2]]\n')
    r = _cli(folder, "run", "grid.toml", "--out", "runs", "--no-plots")
    assert r.returncode == 0, r.stderr[-3000:]
    manifest = json.loads((folder / "runs" / "grid" / "study.json").read_text())
    assert manifest["plan"]["cells"][0]["controller"] == f"{folder.resolve() / 'laws.py'}:PDGravity"
    names = [c["name"] for c in json.loads((folder / "runs" / "grid" / "summary.json").read_text())["cells"]]
    assert any("laws.py:PDGravity" in n for n in names) and not any(str(folder) in n for n in names), names
    v = _cli(folder, "view", "runs/grid", "--print-only")
    assert v.returncode == 0, v.stderr[-3000:]
    rrd = Path(v.stdout.split()[-1])
    assert rrd.stat().st_size > 0
    rrd.unlink()


def _installed_law(tmp_path, monkeypatch, dist: str, entry: str) -> None:
    """``mylaws.py`` (LAW) on sys.path, and a distribution ``dist`` registering ``entry`` as its
    PDGravity in the group afismc.controllers (what pip installing a user's package leaves)."""
    (tmp_path / "mylaws.py").write_text(LAW)
    info = tmp_path / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[afismc.controllers]\n{entry} = mylaws:PDGravity\n")
    monkeypatch.syspath_prepend(str(tmp_path))


def test_a_law_from_a_module_and_from_an_entry_point(tmp_path, monkeypatch):
    _installed_law(tmp_path, monkeypatch, "mylaws", "pdg")
    by_module = controller_class("mylaws:PDGravity")
    by_entry = controller_class("pdg")
    assert by_module.user_class.__name__ == by_entry.user_class.__name__ == "PDGravity"
    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, np.full(3, 50.0))
    with pytest.warns(NotCompiledWarning):
        law = make_controller("pdg", {"kp_nm_per_rad": 10.0}, ctx)
    z = np.zeros((1, 3))
    q = np.array([[0.1, 0.0, 0.0]])
    tau = law(q, z, z, z, z)
    np.testing.assert_allclose(tau, make_belief("planar3", "corrected").gravity(q) - 10.0 * q)


def test_an_entry_point_named_like_a_built_in_law_is_refused(tmp_path, monkeypatch):
    _installed_law(tmp_path, monkeypatch, "shadow", "ismc")
    with pytest.raises(ConfigError, match=r"the entry point 'ismc' .*mylaws:PDGravity.* built-in law 'ismc'"):
        controller_class("ismc")


@pytest.mark.parametrize("law, params, message", [
    (LAW, {"kp": 1.0}, "unknown key 'controller_params.kp' for .*; allowed keys here: kd_nm_s_per_rad, kp_nm_per_rad"),
    (LAW, {"kp_nm_per_rad": "high"}, "controller_params.kp_nm_per_rad' = 'high'; allowed: a finite number"),
    (LAW.replace('"gain"', '"huge"'), {}, r"TUNABLE\['kp_nm_per_rad'\] = 'huge'; allowed: 'gain', 'order'"),
    (LAW.replace("class PDGravity", "class Other"), {}, "has no class 'PDGravity'; its classes: Other"),
    (LAW + "\nraise RuntimeError('broken')\n", {}, "fails when imported: RuntimeError: broken"),
])
def test_a_bad_law_is_refused_naming_it(tmp_path, law, params, message):
    path = tmp_path / f"law{abs(hash(message)) % 10**6}.py"
    path.write_text(law)
    with pytest.raises(ConfigError, match=message):
        controller_config(f"{path}:PDGravity", params)


def test_a_wrong_torque_shape_is_an_error_naming_the_law(tmp_path):
    path = tmp_path / "bad.py"
    path.write_text(LAW.replace("return g - self.kp", "return (g - self.kp")
                    .replace("(dq - dq_d)\n", "(dq - dq_d))[:, :2]\n"))
    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, np.full(3, 50.0))
    with pytest.warns(NotCompiledWarning):
        law = make_controller(f"{path}:PDGravity", {}, ctx)
    z = np.zeros((1, 3))
    with pytest.raises(ConfigError, match=r"returned torques of shape \(1, 2\); allowed: \(1, 3\)"):
        law(z, z, z, z, z)


@pytest.mark.parametrize("body, message", [
    ("import sys; sys.exit(0)", r"its __call__ failed at tick 0 .*SystemExit"),
    ("raise KeyboardInterrupt", r"its __call__ failed at tick 0 .*KeyboardInterrupt"),
    ("return np.full(q.shape, np.inf)", r"returned a torque of inf N m \(joint 1\) at tick 0; allowed: finite"),
    ("return np.full(q.shape, 1.0 + 2.0j)", r"returned torques of dtype complex128 .* allowed: real numbers"),
    ("return np.full(q.shape, 'x')", r"returned torques of dtype <U1 .* allowed: real numbers"),
], ids=["sys.exit", "KeyboardInterrupt", "inf", "complex", "strings"])
def test_what_a_law_returns_or_raises_is_its_own_error(tmp_path, body, message):
    """A law's sys.exit(), its own KeyboardInterrupt, and a non-finite or non-real torque are the
    law's failure (ConfigError naming it, exit 2), never afismc's exit status or a saturated run."""
    path = tmp_path / "odd.py"
    path.write_text(LAW.replace("        return g - self.kp", f"        {body}\n        return g - self.kp"))
    ctx = Context(make_belief("planar3", "corrected"), 3, 0.001, np.full(3, 50.0))
    with pytest.warns(NotCompiledWarning):
        law = make_controller(f"{path}:PDGravity", {}, ctx)
    z = np.zeros((1, 3))
    with pytest.raises(ConfigError, match=rf"controller .*odd\.py:PDGravity.*: {message}"):
        law(z, z, z, z, z)


def test_tuning_searches_what_a_law_declares_per_joint_and_lambda():
    smc = controller_config("smc", {"lambda_per_s": [10.0, 20.0, 30.0]})
    keys = [d.key for d in search_space("smc", smc)]
    assert keys == ["lambda_per_s[0]", "lambda_per_s[1]", "lambda_per_s[2]", "gain_nm"]
    assert [d.key for d in search_space("ismc", controller_config("ismc", {}))] == ["kp_per_s", "ki_per_s2",
                                                                                   "gamma_nm"]


def test_a_law_that_declares_nothing_tunable_is_not_tuned(tmp_path):
    from afismc.sim.case import case_from_dict
    from afismc.sim.references import StepRef
    from afismc.studies.tuning import TuningConfig, tune_case

    path = tmp_path / "fixed.py"
    path.write_text(textwrap.dedent(LAW).replace('TUNABLE = {"kp_nm_per_rad": "gain", "kd_nm_s_per_rad": (1.0, 100.0, '
                                                 '"log")}', "TUNABLE = {}"))
    with pytest.warns(NotCompiledWarning):
        case = case_from_dict({}, {"name": "fixed", "controller": f"{path}:PDGravity", "duration_s": 0.1})
    with pytest.raises(ConfigError, match="declares nothing tunable"):
        tune_case(case, TuningConfig(cases=("fixed",), budget=3, reference=StepRef(), sampler="random"))


COMPILED = '''
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from afismc.config import param
from afismc.controllers.base import Controller


@dataclass(frozen=True)
class FastPDConfig:
    kp_nm_per_rad: tuple[float, ...] = param((300.0,), doc="Kp, N m/rad")


class FastPDParams(NamedTuple):
    kp: np.ndarray


@numba.njit(nogil=True)
def fast_pd_law(r0, r1, k, q, dq, q_d, dq_d, ddq_d, M0, N0, g0, p, st, out):
    for r in range(r0, r1):
        for i in range(q.shape[1]):
            out[0, r, i] = g0[r, i] - p.kp[i] * (q[r, i] - q_d[r, i]) - 20.0 * (dq[r, i] - dq_d[r, i])


class FastPD(Controller):
    """The same PD + gravity, written to the compiled protocol."""
    name = "fast_pd"
    Config = FastPDConfig
    MODEL = "gravity"
    TUNABLE = {"kp_nm_per_rad": "gain"}
    law = staticmethod(fast_pd_law)

    @staticmethod
    def params(config, context):
        return FastPDParams(kp=np.full(context.n_joints, float(config.kp_nm_per_rad[0])))
'''


def test_a_law_written_to_the_compiled_protocol_runs_compiled(tmp_path, recwarn):
    from afismc.sim.case import assemble, case_from_dict
    from afismc.sim.simulate import Run, run_case

    (tmp_path / "fast.py").write_text(COMPILED)
    (tmp_path / "slow.py").write_text(LAW)
    fast = case_from_dict({}, {"name": "fast", "controller": f"{tmp_path / 'fast.py'}:FastPD", "duration_s": 0.5,
                               "controller_params": {"kp_nm_per_rad": 300.0}})
    assert Run(assemble(fast), record=False)._law is not None          # the compiled tick runs it
    assert not [w for w in recwarn if issubclass(w.category, NotCompiledWarning)]
    with pytest.warns(NotCompiledWarning):
        slow = case_from_dict({}, {"name": "slow", "controller": f"{tmp_path / 'slow.py'}:PDGravity",
                                   "duration_s": 0.5})
    a, b = run_case(fast), run_case(slow)
    np.testing.assert_allclose(a.signals["q_rad"], b.signals["q_rad"], rtol=0, atol=1e-9)


STATEFUL = '''
import numpy as np


class Integrating:
    """A PI law whose integral lives from __init__ on (reset does not clear it)."""
    PARAMS = {}
    SIGNALS = {}

    def __init__(self, params, context):
        self.belief, self.dt = context.belief, context.dt_s
        self.integral = 0.0

    def reset(self, batch):
        self.signals = {}

    def __call__(self, q, dq, q_d, dq_d, ddq_d):
        self.integral = self.integral + (q - q_d) * self.dt
        return self.belief.gravity(q) - 300.0 * (q - q_d) - 30.0 * (dq - dq_d) - 500.0 * self.integral
'''


def test_a_laws_state_does_not_leak_between_a_studys_runs(tmp_path):
    """Every run gets a fresh instance of the law: a batch's results do not depend on its thread
    count, nor a run on the runs before it on the same worker."""
    import dataclasses

    from afismc.sim.case import case_from_dict
    from afismc.sim.simulate import run_batch, run_case
    from afismc.studies.study import run_seed

    (tmp_path / "stateful.py").write_text(STATEFUL)
    base = case_from_dict({}, {"name": "pi", "controller": f"{tmp_path / 'stateful.py'}:Integrating",
                               "duration_s": 0.2, "uncertainty": {"param_spread": 0.2}})
    cases = [dataclasses.replace(base, seed=run_seed(3, k)) for k in range(6)]
    with pytest.warns(NotCompiledWarning):
        one, two = run_batch(cases, threads=1), run_batch(cases, threads=2)
        alone = [run_case(c).metrics["rms_rad"] for c in cases]
    assert np.array_equal(one.metrics["rms_rad"], two.metrics["rms_rad"])
    assert np.allclose(one.metrics["rms_rad"], alone, rtol=1e-12, atol=0)


def test_a_gain_that_starts_at_zero_is_refused_before_tuning(tmp_path):
    """A TUNABLE 'gain' searched around a start of 0 would give the same trial budget times: refused."""
    from afismc.sim.case import case_from_dict
    from afismc.studies.tuning import TuningConfig, tune_case

    (tmp_path / "law.py").write_text(LAW.replace('"kp_nm_per_rad": 300.0', '"kp_nm_per_rad": 0.0'))
    case = case_from_dict({}, {"name": "zero", "controller": f"{tmp_path / 'law.py'}:PDGravity", "duration_s": 0.1})
    cfg = TuningConfig(cases=("zero",), budget=3, reference=case.reference, duration_s=0.1)
    with pytest.raises(ConfigError, match=r"controller_params.kp_nm_per_rad starts at 0; .* a positive start"):
        tune_case(case, cfg)


@pytest.mark.parametrize("edit, match", [
    (('SIGNALS = {"gravity_nm": "N m"}', 'SIGNALS = {"gravity nm": "N m"}'), "SIGNALS names 'gravity nm'"),
    (('SIGNALS = {"gravity_nm": "N m"}', 'SIGNALS = {"a.b": "N m"}'), "SIGNALS names 'a.b'"),
    (('SIGNALS = {"gravity_nm": "N m"}', 'SIGNALS = {"p/q": "N m"}'), "SIGNALS names 'p/q'"),
    (('"kd_nm_s_per_rad": (1.0, 100.0, "log")', '"kd_nm_s_per_rad": (-1e308, 1e308, "linear")'),
     r"TUNABLE\['kd_nm_s_per_rad'\].*within \+-1e15"),
])
def test_bad_signal_names_and_unsearchable_ranges_are_refused_at_load(tmp_path, edit, match):
    """Issue 30, item 7: a SIGNALS name that is no protobuf field or Rerun path, a TUNABLE range
    Optuna cannot sample: refused when the law loads, naming the class and the key."""
    (tmp_path / "law.py").write_text(LAW.replace(*edit))
    with pytest.raises(ConfigError, match=match):
        controller_class(f"{tmp_path / 'law.py'}:PDGravity")


@pytest.mark.parametrize("value", ["'x'", "np.zeros((2, 2, 2))", "1j * q"])
def test_a_signal_of_the_wrong_shape_or_kind_is_refused_naming_it(tmp_path, value):
    from afismc.sim.case import case_from_dict
    from afismc.sim.simulate import run_case

    law = LAW.replace('self.signals["gravity_nm"] = g', f'self.signals["gravity_nm"] = {value}')
    (tmp_path / "law.py").write_text(law)
    case = case_from_dict({}, {"name": "bad", "controller": f"{tmp_path / 'law.py'}:PDGravity", "duration_s": 0.01})
    with pytest.raises(ConfigError, match=r"self.signals\['gravity_nm'\] at tick 0 .*allowed: real numbers"):
        run_case(case)


def test_loading_a_law_writes_no_bytecode_beside_it(tmp_path):
    (tmp_path / "law.py").write_text(LAW)
    controller_class(f"{tmp_path / 'law.py'}:PDGravity")
    assert not (tmp_path / "__pycache__").exists()


@pytest.mark.parametrize("edit, message", [
    (("out[0, r, i] = g0", "out[0, r, i + 5] = g0"), "failed in ticks 0..49: IndexError: index is out of bounds"),
    (("    for r in range(r0, r1):\n",
      "    if k == 3:\n        raise ValueError('bad tick')\n    for r in range(r0, r1):\n"),
     "failed in ticks 0..49: ValueError: bad tick"),
    (("p.kp[i]", "p.kp[i] + 'x'"), "does not compile: TypingError"),
])
def test_a_compiled_laws_faults_are_its_errors_naming_it(tmp_path, edit, message):
    """A user's law to the compiled protocol that writes past an array (before: exit 0 with wrong
    torques, or a segfault), raises, or does not type-check (before: a numba traceback, exit 1)
    is a ConfigError naming the law (exit 2); its logs are closed as failed."""
    from click.testing import CliRunner

    from afismc.apps.cli import main

    (tmp_path / "law.py").write_text(COMPILED.replace(*edit))
    (tmp_path / "c.toml").write_text('[defaults]\nduration_s = 0.05\n[[cases]]\nname = "c"\n'
                                     'controller = "law.py:FastPD"\n')
    r = CliRunner().invoke(main, ["run", str(tmp_path / "c.toml"), "--out", str(tmp_path / "runs"), "--no-plots"])
    assert r.exit_code == 2, r.output
    text = " ".join(r.output.split())
    assert "law.py:FastPD" in text and message in text, text
    assert "Traceback" not in r.output
