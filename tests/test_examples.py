"""The notebook example runs as written: every code cell of examples/compare_laws.ipynb executed in
order, in a fresh folder, as a user running it top to bottom would (IPython's ``%`` magics are
the one thing skipped: they only choose how figures show)."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_notebook_example_runs_and_compares_the_three_laws(tmp_path, monkeypatch):
    import matplotlib

    monkeypatch.chdir(tmp_path)
    backend = matplotlib.get_backend()
    matplotlib.use("Agg")                        # plt.show() in a notebook: nothing to show here
    nb = json.loads((ROOT / "examples" / "compare_laws.ipynb").read_text())
    scope: dict = {"__name__": "__main__"}
    try:
        for cell in nb["cells"]:
            if cell["cell_type"] != "code":
                continue
            assert cell["outputs"] == [] and cell["execution_count"] is None   # committed without outputs
            src = "".join(line for line in cell["source"] if not line.lstrip().startswith("%"))
            exec(compile(src, f"compare_laws.ipynb cell {cell['id']}", "exec"), scope)
    finally:
        import matplotlib.pyplot as plt

        plt.close("all")
        matplotlib.use(backend)
    results = scope["results"]
    assert list(results) == ["mine", "ISMC", "AFISMC"]
    assert all(r.ok and 0 < r.metrics["rms_rad"] < 0.05 for r in results.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_law.py"]       # nothing else written
