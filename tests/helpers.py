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


def docs_pages() -> dict[str, str]:
    """The README and every page of the docs written by hand (docs/**/*.md, not the generated ones),
    by path relative to the repository: what a user reads, which the tests run as written."""
    pages = {"README.md": (ROOT / "README.md").read_text()}
    for p in sorted((ROOT / "docs").rglob("*.md")):
        rel = p.relative_to(ROOT).as_posix()
        if not rel.startswith(("docs/_build/", "docs/generated/")):
            pages[rel] = p.read_text()
    return pages


def docs_page(rel: str) -> str:
    return (ROOT / rel).read_text()


def readme_duckdb_example(which: str = "runs/claims/table") -> str:
    """The docs' DuckDB query of a study's table that reads ``which`` (tests/test_study.py runs
    each on a sweep)."""
    text = "\n".join(docs_pages().values())
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "duckdb" in b and which in b]
    assert len(blocks) == 1, f"the docs have no DuckDB example reading {which}"
    return blocks[0]
