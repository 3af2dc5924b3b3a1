"""The README's API example runs as written, and its commands exist in the Makefile."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_python_example_runs():
    text = (ROOT / "README.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "run_case(case)" in b]
    assert len(blocks) == 1, "README has no python API example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["tau"].shape == (4, 3)
    assert namespace["result"].ok
    assert namespace["err"] < 1e-9
    assert namespace["batch"].ok.all() and len(namespace["batch"].cases) == 20


def test_readme_commands_are_make_targets():
    text = (ROOT / "README.md").read_text()
    makefile = (ROOT / "Makefile").read_text()
    for target in re.findall(r"^make (\w[\w-]*)", text, re.M):
        assert re.search(rf"^{target}:", makefile, re.M), target
    for name in re.findall(r"make experiment NAME=(\w+)", text):
        assert (ROOT / "experiments" / f"{name}.toml").exists()


def readme_duckdb_example(which: str = "runs/claims/table") -> str:
    """The README's DuckDB query of a study's table that reads ``which`` (tests/test_study.py runs
    each on a sweep)."""
    text = (ROOT / "README.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "duckdb" in b and which in b]
    assert len(blocks) == 1, f"README has no DuckDB example reading {which}"
    return blocks[0]


def test_readme_commands_exist_with_their_options():
    """Every `afismc <command> --option` the README shows is a command the CLI has, with that option."""
    from afismc.apps.cli import main
    text = (ROOT / "README.md").read_text()
    shown = re.findall(r"^afismc (\w[\w-]*)([^#\n]*)", text, re.M)
    assert len(shown) >= 8
    for name, rest in shown:
        assert name in main.commands, name
        options = {o for p in main.commands[name].params for o in p.opts}
        for opt in re.findall(r"(?<!\S)(--[\w-]+)", rest):
            assert opt in options, f"afismc {name} {opt}"
