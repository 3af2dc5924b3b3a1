"""The package as a user installs it: a built wheel, in a venv of its own, from a folder outside the
checkout.  The wheel's dependencies come from this test run's environment (a ``.pth`` line, which
does not run that environment's own ``.pth`` files, so the checkout's editable install is not
seen); ``.ci/run`` also installs the wheel with its dependencies from the registry into a bare venv."""

from __future__ import annotations

import ast
import json
import os
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from helpers import ROOT

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("wheel")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the tracked sources (setuptools builds in the source tree's
    build/, which a test must not write into the checkout)."""
    src = tmp_path_factory.mktemp("src")
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard", "afismc", "models",
                            "experiments", "pyproject.toml", "README.md"], capture_output=True, text=True,
                           check=True).stdout.split()
    for f in files:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
                   check=True, capture_output=True)
    (path,) = out.glob("afismc-*.whl")
    return path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A venv holding only the wheel, with this environment's packages beside it; returns its python."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    Path(purelib, "zz_test_deps.pth").write_text("\n".join(deps) + "\n")
    with zipfile.ZipFile(wheel) as z:
        z.extractall(purelib)
    # the console script pip would write
    (venv / "bin" / "afismc").write_text(f"#!{py}\nfrom afismc.apps.cli import main\nmain()\n")
    (venv / "bin" / "afismc").chmod(0o755)
    return py


def test_every_subpackage_is_in_the_wheel_list():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.relative_to(ROOT).parts[:-1]) for p in (ROOT / "afismc").rglob("__init__.py")}
    assert found <= listed, f"subpackages missing from pyproject's packages: {sorted(found - listed)}"


def test_the_wheel_carries_every_robot_and_experiment(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for xml in (ROOT / "models").rglob("*.xml"):
        assert f"afismc/models/{xml.relative_to(ROOT / 'models').as_posix()}" in names
    assert "afismc/models/menagerie_ur5e/LICENSE" in names
    for toml in (ROOT / "experiments").glob("*.toml"):
        assert f"afismc/experiments/{toml.name}" in names


@pytest.mark.slow          # pip installs the wheel into a fresh venv (a minute); make wheel-check does it too
def test_the_installed_wheel_runs_an_experiment_from_any_folder(installed, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    where = subprocess.run([str(installed), "-c", "import afismc, afismc.robots.robot as r; "
                            "print(afismc.__file__); print(r.MODELS_DIR)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, check=True).stdout.split()
    pkg = Path(where[0]).parent
    assert not pkg.is_relative_to(ROOT) and Path(where[1]) == pkg / "models"
    listing = subprocess.run([str(installed.parent / "afismc"), "list"], cwd=tmp_path, env=env,
                             capture_output=True, text=True)
    assert listing.returncode == 0, listing.stderr
    assert "ramp" in listing.stdout and "ur5e" in listing.stdout
    # a shipped experiment by its name (make wheel-check, in CI, runs it with its logs and plots too)
    proc = subprocess.run([str(installed.parent / "afismc"), "run", "ramp", "--no-plots", "--no-logs",
                           "--out", "out"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "out" / "ramp" / "summary.json").read_text())
    assert all(c["status"] == "ok" for c in summary["cases"])
    # the shipped experiments of each robot load from the installed package (the Menagerie arm's MJCF
    # is found through its relative path, ../models/...), and their plants compile; every shipped file
    # is listed (the studies' thousands of cells are loaded by make wheel-check's runs, not here)
    probe = ("from afismc.shipped import shipped_experiments; from afismc.experiment import load_experiment; "
             "from afismc.sim.plant import Plant; "
             "exps = [load_experiment(n) for n in ('ramp', 'puma560', 'ur5e')]; "
             "[Plant(c.plant, c.control_period_s) for e in exps for c in e.cases[:1]]; "
             "print(len(shipped_experiments()))")
    loaded = subprocess.run([str(installed), "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert loaded.returncode == 0 and int(loaded.stdout) >= 18, loaded.stderr
    assert not (pkg / "__pycache__").exists() or os.access(pkg / "__pycache__", os.W_OK)


@pytest.mark.slow
def test_provenance_of_an_installed_package_is_its_version(installed, tmp_path):
    # installed inside someone else's git repository: its commit is not afismc's
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    out = subprocess.run([str(installed), "-c", "import json; from afismc.logs.runinfo import provenance; "
                          "print(json.dumps(provenance()))"], cwd=tmp_path, capture_output=True, text=True,
                         check=True).stdout
    prov = json.loads(out)
    assert prov["git_commit"] == "installed" and prov["afismc_version"] != "not installed"


def test_no_module_finds_files_by_the_checkout_layout():
    """Only afismc.shipped (and the bench, which measures source trees) may look above the package."""
    offenders = []
    for path in (ROOT / "afismc").rglob("*.py"):
        rel = path.relative_to(ROOT).as_posix()
        if rel in ("afismc/shipped.py", "afismc/apps/bench.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute) \
                    and node.value.attr == "parents":
                offenders.append(f"{rel}:{node.lineno}")
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Path" and node.args \
                    and isinstance(node.args[0], ast.Constant) and node.args[0].value in ("experiments", "models"):
                offenders.append(f"{rel}:{node.lineno}")
    assert offenders == []
