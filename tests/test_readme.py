"""The README's API example runs as written, and its commands exist in the Makefile."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_python_example_runs():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "README has no python example"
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
