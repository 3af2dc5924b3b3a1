"""Helpers the test modules share (a plain module: tests import it, never each other or conftest)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from afismc.experiment import load_experiment

ROOT = Path(__file__).resolve().parent.parent


def random_states(rng, n, speed_rad_s=2.0):
    q = rng.uniform(-np.pi, np.pi, (n, 3))
    dq = rng.uniform(-speed_rad_s, speed_rad_s, (n, 3))
    return q, dq


def ramp_uncertain_case(duration_s=2.5, **over):
    exp = load_experiment(ROOT / "experiments" / "ramp_uncertain.toml")
    case = next(c for c in exp.cases if c.controller == "afismc")
    return exp, dataclasses.replace(case, duration_s=duration_s, **over)


def readme_duckdb_example(which: str = "runs/claims/table") -> str:
    """The README's DuckDB query of a study's table that reads ``which`` (tests/test_study.py runs
    each on a sweep)."""
    text = (ROOT / "README.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "duckdb" in b and which in b]
    assert len(blocks) == 1, f"README has no DuckDB example reading {which}"
    return blocks[0]
