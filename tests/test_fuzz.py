"""Property-based fuzzing of the experiment loader and of what it accepts (hypothesis, seeded).

Every mutated file either loads or raises ConfigError (never another exception); every case it
accepts runs (capped at a few ticks) to ``ok`` with finite metrics or to a divergence with a
reason.  `make test` tries a few hundred mutations; `.ci/run` a longer campaign (``-m fuzz``,
HYPOTHESIS_PROFILE=long).  Failing inputs found are kept in tests/fuzz_regressions/ and
replayed here (as the parsed document, JSON: the loader's input after TOML).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from afismc.errors import ConfigError
from afismc.experiment import experiment_from_data, load_experiment
from afismc.sim.simulate import run_case

ROOT = Path(__file__).resolve().parent.parent
REGRESSIONS = Path(__file__).resolve().parent / "fuzz_regressions"
SWEEPS = {"claims", "design_set", "table4_1_search", "realism"}   # too slow to load hundreds of times
BASES = [tomllib.loads(p.read_text()) for p in sorted((ROOT / "experiments").glob("*.toml")) if p.stem not in SWEEPS]
BASES.append(tomllib.loads("""
[sweep]
runs = 2
[sweep.grid]
controller = ["ismc", "afismc"]
[[sweep.axes]]
name = "reference"
[[sweep.axes.levels]]
label = "circle"
reference = { kind = "circle" }
[defaults]
duration_s = 0.5
[[cases]]
name = "S"
controller = "ismc"
"""))

settings.register_profile("default", max_examples=int(os.environ.get("AFISMC_FUZZ_EXAMPLES", 250)),
                          derandomize=True, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("long", max_examples=int(os.environ.get("AFISMC_FUZZ_EXAMPLES", 4000)),
                          derandomize=True, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("campaign", max_examples=int(os.environ.get("AFISMC_FUZZ_EXAMPLES", 10000)),
                          derandomize=False, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

NASTY = st.one_of(
    st.integers(min_value=-2**70, max_value=2**70), st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3), st.floats(-2.0, 2.0), st.integers(-10, 10), st.floats(1e-9, 1e-2),
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=7), st.lists(st.integers(-2, 7), max_size=4),
    st.sampled_from(["ramp", "sine", "step", "quintic", "line", "circle", "sign", "sat", "up", "down", "RK4",
                     "Euler", "implicit", "puma560", "planar3", "as_printed", "nominal", "rigid", "sine",
                     "constant", "at_rest_on_reference", "integrated", "eq3.53", "thesis", "magnitude",
                     "none", "loop", "fixed", "tpe", "random", "rms_rad", "chattering_nm_per_s"]),
    st.sampled_from([0, -1, 1, 2**64, 10**400, 1e-300, 5e-324, 1e300, -0.0, "", "ramp", "x" * 300, True,
                     [], [[]], {}, [0.0] * 7, [1e200], {"kind": ["ramp"]}, "corrected", "afismc", "j1"]),
    st.text(max_size=8), st.booleans(),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.dictionaries(st.sampled_from(["kind", "x", "name", "runs"]), st.integers(-3, 3), max_size=2),
)


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def _set(doc, path, value):
    if not path:
        return value
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    parent[path[-1]] = value
    return doc


def _delete(doc, path):
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    if isinstance(parent, dict):
        parent.pop(path[-1], None)
    elif isinstance(parent, list) and len(parent) > 1:
        parent.pop(path[-1])
    return doc


@st.composite
def mutated(draw):
    doc = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 6))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "wrap"]))
        try:
            if op == "replace":
                doc = _set(doc, path, copy.deepcopy(draw(NASTY)))
            elif op == "delete":
                doc = _delete(doc, path)
            elif op == "add":
                target = doc
                for p in path[:-1]:
                    target = target[p]
                if isinstance(target, dict):
                    target[draw(st.sampled_from(["zzz", "seed", "name", "kind", "weld", "reference"]))] = \
                        copy.deepcopy(draw(NASTY))
            else:
                value = doc
                for p in path:
                    value = value[p]
                doc = _set(doc, path, copy.deepcopy(draw(st.sampled_from([[value], {"x": value}, [[value]]]))))
        except (KeyError, IndexError, TypeError):
            pass
    return doc


@st.composite
def perturbed(draw):
    """One or two values changed to another of the same type (a scale, a sign, a neighbour), so
    that most documents load and their cases run."""
    doc = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 2))):
        leaves = [p for p in _paths(doc) if p and not isinstance(_get(doc, p), (dict, list))]
        if not leaves:
            break
        path = draw(st.sampled_from(leaves))
        old = _get(doc, path)
        if isinstance(old, bool):
            new = not old
        elif isinstance(old, (int, float)):
            new = type(old)(old * draw(st.sampled_from([-1, 0, 0.5, 2, 10, 100, 1e-3, 1e6])) + draw(
                st.sampled_from([0, 1, -1])))
        else:
            new = draw(NASTY)
        doc = _set(doc, path, copy.deepcopy(new))
    return doc


def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


DOCUMENTS = st.one_of(mutated(), perturbed())


def _accepted_cases_run(exp) -> None:
    cases = exp.cases if exp.study is None else [exp.study.case(0)]
    for case in cases[:3]:
        short = dataclasses.replace(case, duration_s=min(case.duration_s, 20 * case.control_period_s))
        res = run_case(short)
        if res.ok:
            for k, v in res.metrics.items():
                if isinstance(v, float):
                    assert math.isfinite(v), (case.name, k, v)
        else:
            assert res.error and "diverged" in res.error, res.error


def check_document(doc) -> None:
    """The loader's contract on one document: returns or raises ConfigError; what it accepts runs."""
    doc = copy.deepcopy(doc)             # the loader may keep references into it
    try:
        exp = experiment_from_data(doc, Path("fuzz.toml"))
    except ConfigError as exc:
        assert "fuzz.toml" in str(exc)
        return
    _accepted_cases_run(exp)


@given(DOCUMENTS)
def test_the_loader_returns_or_raises_config_error(doc):
    check_document(doc)


@pytest.mark.fuzz
@given(DOCUMENTS)
def test_the_loader_returns_or_raises_config_error_long(doc):
    """The longer campaign (`pytest -m fuzz`, HYPOTHESIS_PROFILE=long in .ci/run)."""
    check_document(doc)


@pytest.mark.parametrize("path", sorted(REGRESSIONS.glob("*.json")), ids=lambda p: p.stem)
def test_kept_fuzz_finds_stay_fixed(path):
    """Each file: what a campaign found ("found") and the document (a parsed experiment file)."""
    import json

    check_document(json.loads(path.read_text())["document"])


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe not utf-8", "not UTF-8"),
    (b"x = " + b"[" * 600 + b"]" * 600, "nested too deep"),
    (b"description = 1\n", "'description' must be a string"),
    (b"= = =", "not valid TOML"),
    (b"", "'cases' must be a non-empty array"),
])
def test_unreadable_files_are_refused_cleanly(tmp_path, content, message):
    p = tmp_path / "bad.toml"
    p.write_bytes(content)
    with pytest.raises(ConfigError, match=message):
        load_experiment(p)


def test_the_documented_failures_are_refused_before_anything_runs(tmp_path):
    """The loader failures the reliability issue listed, one each (every one names file and key)."""
    base = '[defaults]\nduration_s = 0.2\n[[cases]]\nname = "A"\ncontroller = "ismc"\n'
    bad = {
        "reference = 5\n": "reference' must be a table",
        "controller_params = 5\n": "controller_params' must be a table",
        'reference = { kind = ["ramp"] }\n': "reference.kind' = \\['ramp'\\] is not allowed",
        "seed = 18446744073709551616\n": "seed' = 18446744073709551616 is out of range",
        f"duration_s = {10**400}\n": "duration_s' = .* is out of range",
        'plant = { weld = ["j1", "j2", "j3"], weld_rad = [0.0, 0.0, 0.0] }\n': "welds every joint",
        "plant = { mass_scale = [1e-300] }\n": "MuJoCo cannot compile",
        "plant = { timestep_s = 5e-324 }\n": "physics steps of timestep_s",
        "plant = { timestep_s = 1e-9 }\n": "at most 10000 steps per control tick",
        "duration_s = 0.0001\n": "less than one control_period_s",
        "duration_s = 3600.0\ncontrol_period_s = 0.0001\nplant = { timestep_s = 0.0001 }\n": "would record",
        'reference = { kind = "step", height_rad = [1e200] }\n': "q_d reaches",
        "thesis = { rms_rad = nan }\n": "must be a finite number",
        'uncertainty = { disturbance_nm = [1.0, 2.0] }\n': "disturbance_nm' must have 1 or 3 elements",
        'name = ""\n': "must not be empty",
        f'name = "{"x" * 300}"\n': "at most 120",
    }
    for extra, message in bad.items():
        p = tmp_path / "bad.toml"
        p.write_text(base.replace('controller = "ismc"\n', 'controller = "ismc"\n' + extra)
                     if not extra.startswith("name") else base.replace('name = "A"\n', extra))
        with pytest.raises(ConfigError, match=message) as info:
            load_experiment(p)
        assert str(p) in str(info.value), extra
    clash = tmp_path / "clash.toml"
    clash.write_text(base + '[[cases]]\nname = "A%"\ncontroller = "ismc"\n'
                     '[[cases]]\nname = "Apct"\ncontroller = "ismc"\n')
    with pytest.raises(ConfigError, match="give the same file name 'Apct'"):
        load_experiment(clash)


def test_random_arrays_of_noise_never_crash_the_loader():
    rng = np.random.default_rng(0)
    for _ in range(50):
        doc = {"cases": [{"name": "N", "controller": "ismc",
                          "reference": {"kind": "sine", "amplitude_rad": rng.normal(0, 10, 3).tolist(),
                                        "frequency_hz": np.abs(rng.normal(0, 50, 3)).tolist()}}]}
        check_document(doc)
