"""The README's and the docs' examples run as written, and their commands exist in the Makefile and
the command line."""

import re

from helpers import ROOT, docs_page, docs_pages


def test_readme_python_example_runs():
    text = docs_page("docs/reference/api.md")
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "run_case(case)" in b]
    assert len(blocks) == 1, "the API page has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], "docs/reference/api.md", "exec"), namespace)
    assert namespace["tau"].shape == (4, 3)
    assert namespace["result"].ok
    assert namespace["err"] < 1e-9
    assert namespace["batch"].ok.all() and len(namespace["batch"].cases) == 20


def test_readme_commands_are_make_targets():
    text = "\n".join(docs_pages().values())
    makefile = (ROOT / "Makefile").read_text()
    for target in re.findall(r"^make (\w[\w-]*)", text, re.M):
        assert re.search(rf"^{target}:", makefile, re.M), target
    for name in re.findall(r"make experiment NAME=(\w+)", text):
        assert (ROOT / "experiments" / f"{name}.toml").exists()


def test_readme_commands_exist_with_their_options():
    """Every `afismc <command> --option` the docs show is a command the CLI has, with that option."""
    from afismc.apps.cli import main
    text = "\n".join(docs_pages().values())
    shown = re.findall(r"^afismc (\w[\w-]*)([^#\n]*)", text, re.M)
    assert len(shown) >= 8
    for name, rest in shown:
        assert name in main.commands, name
        options = {o for p in main.commands[name].params for o in p.opts}
        for opt in re.findall(r"(?<!\S)(--[\w-]+)", rest):
            assert opt in options, f"afismc {name} {opt}"


def _own_files(page: str) -> dict[str, str]:
    body = docs_page(page)
    return {b.splitlines()[0].strip("<!-#> ").strip(): b for _, b in re.findall(r"```(xml|toml|python)\n(.*?)```",
                                                                               body, re.S)}


def test_readme_your_own_arm_and_law_run_as_written(tmp_path):
    """The docs' "Your own arm" and "Your own law": each file under 30 lines, run through the CLI
    from a folder of the user's own."""
    import json
    import subprocess
    import sys

    files = _own_files("docs/guide/own_arm.md") | _own_files("docs/guide/own_law.md")
    assert set(files) == {"arm2.xml", "arm2.toml", "laws.py", "mylaw.toml"}
    for name, body in files.items():
        assert len(body.splitlines()) < 30, name
        (tmp_path / name).write_text(body)
    for exp in ("arm2", "mylaw"):
        r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", f"{exp}.toml", "--no-plots"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        cases = json.loads((tmp_path / "runs" / exp / "summary.json").read_text())["cases"]
        assert all(c["ok"] for c in cases), exp
    rms = {c["name"]: c["metrics"]["rms_rad"]
           for c in json.loads((tmp_path / "runs" / "arm2" / "summary.json").read_text())["cases"]}
    assert rms["afismc"] < 1e-5 < rms["afismc, model 30 % light"]


def test_the_readme_is_short_and_copies_no_measured_figure():
    """The README says what afismc is, the two commands, one picture and where the docs are; its
    figures live in the files that measure them (reports/, bench/), which it links."""
    text = docs_page("README.md")
    assert len(text.splitlines()) <= 60
    assert "make test" in text and "make experiment NAME=ramp" in text and "](reports/" in text
    assert not re.search(r"\d+(\.\d+)? ?(s|ms|µs|us|MB|min|minutes|x|×)\b", text), "a measured figure in README"


def test_the_readmes_verdicts_are_the_reports():
    """The three claims-matrix verdicts the README quotes are reports/claims.json's, as the report
    states them (make report rewrites both; a stale README fails here)."""
    import json

    from afismc.studies.verdict import short

    text = " ".join(docs_page("README.md").split())
    verdicts = json.loads((ROOT / "reports" / "claims.json").read_text())["counts"]["verdict"]
    for pair in ("AFISMC vs ISMC", "AFISMC vs ISMC slope-matched", "AFISMC tuned vs ISMC tuned"):
        assert short(verdicts[pair]) in text, pair
