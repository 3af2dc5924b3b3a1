"""Check that a change keeps behaviour bit for bit: run the shipped experiments on an old commit and
on the working tree, then compare every summary.json metric and every recorded array.

    python scripts/bit_identity.py OLD_COMMIT [--only ramp,step] [--cache DIR]
                                   [--expect EXPERIMENT:METRIC:MAX_RELATIVE ...]

The old commit is exported with ``git archive`` into a temporary folder and run with this
interpreter (so both sides use the same numpy, MuJoCo and numba); each side runs
``afismc run experiments/<name>.toml --no-plots --no-logs`` in a fresh process.  Compared:

* every case's ``ok``, ``error`` and every metric in summary.json (floats exactly);
* every array of every ``<case>.npz`` (same names, shapes, dtypes and bytes);
* a study's (``[montecarlo]``) per-run seed, ok, failed_at_s, link scales and metrics.

Keys that only the new side has (a metric added, say) are listed, not counted as differences;
a key that disappeared is one.  ``--expect montecarlo:cartesian_rms_m:1e-12`` states a known,
explained difference: that metric of that experiment may differ by at most that relative amount
(it is still printed, marked expected); anything else still fails.  An array's difference is
relative to its largest magnitude (``--expect ur5e:q_rad:1e-9``); ``*`` names every metric and
array of the experiment, or, in the first place, every experiment.

Stated tolerance of the inverse-iteration phi rule (issue #28, item 4: ||M0^-1|| of arms with
other than three joints certified to 5e-9 relative instead of LAPACK's eigenvalue):
``--expect ur5e:*:1e-9`` (measured against b0425fe: 68 values of the UR5e differ, the largest by
1.5e-10 relative); three-joint arms are unchanged bit for bit (ramp, table4_1, puma560 checked).

Stated tolerance of FIS-1's piecewise rational form (issue #28, item 3: within 1e-13 of the
output's half-width of the kernel it replaced): ``--expect '*:*:1e-8' --expect
step_compare:overshoot_pct:1`` (measured against 68f78c4 on ramp, step_compare, table4_1,
puma560, ur5e, sine_uncertain: 26, 24, 100, 78, 64 and 25 values differ, the largest by 2.4e-9
relative, in ramp; ramp's ISMC RMS is the same bit for bit; step_compare's AFISMC overshoot is
2.2e-14 % against 0.0, relative 1 only because the old value is 0).

Stated tolerance of FIS-2's piecewise form and the shifted, certified phi rule (issue #28, items 3
and 4: FIS-2 within 1e-13 of its outputs' half-width of the kernel; ||M0^-1|| certified to 5e-9 on
a symmetric M0 itself): the same ``--expect '*:*:1e-8' --expect step_compare:overshoot_pct:1``
(measured against 270231e on all eleven shipped experiments: 0 identical, 11 within, 0 different;
the largest difference 6.5e-9 relative in ur5e, from the phi rule, 8.5e-12 in the others).

The tick's first physics step in mj_step's own calls, the PUMA's M mirrored above its diagonal
and the MuJoCo belief sharing the plant's poses (issue #28, item 4): the same ``--expect
'*:*:1e-8' --expect step_compare:overshoot_pct:1`` (measured against ed66841 on the fourteen
experiments that are not studies, and montecarlo: 14 identical bit for bit, 1 within, 0 different;
puma560 differs in 3 values by at most 6.7e-20 relative, from M's upper triangle, which now equals
its lower one to the bit instead of to an ulp).

Exit status 0 when everything is identical, 1 otherwise (each difference is printed with its
size).  ``--cache DIR`` keeps the old side's outputs in DIR and reuses them on the next call.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def experiments(root: Path) -> list[str]:
    return sorted(p.stem for p in (root / "experiments").glob("*.toml"))


def export(commit: str, dest: Path) -> str:
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", commit], capture_output=True, text=True,
                         check=True).stdout.strip()
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", sha], capture_output=True,
                             check=True).stdout
    with tarfile.open(fileobj=__import__("io").BytesIO(archive)) as tar:
        tar.extractall(dest, filter="data")
    return sha


def run_side(tree: Path, names: list[str], out: Path) -> dict[str, float]:
    """Run each experiment of ``tree`` with ``tree``'s afismc; returns wall seconds per experiment."""
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")
    # the command line's module by the tree's own layout (afismc/cli.py before the package was
    # grouped, afismc/apps/cli.py after): a name the tree lacks would be found by the editable
    # install's finder in the working tree, and the old side would run new code
    cli = "afismc.apps.cli" if (tree / "afismc" / "apps" / "cli.py").exists() else "afismc.cli"
    code = f"import sys; from {cli} import main; sys.argv[0] = 'afismc'; main()"
    walls = {}
    for name in names:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", code, "run", f"experiments/{name}.toml", "--out", str(out),
                            "--no-plots", "--no-logs"], cwd=tree, env=env, capture_output=True, text=True)
        walls[name] = time.perf_counter() - t0
        if not (out / name / "summary.json").exists():
            raise SystemExit(f"{tree}: experiment {name} wrote no summary (exit {r.returncode}):\n"
                             f"{r.stdout[-2000:]}\n{r.stderr[-4000:]}")
    return walls


ADDED: set[str] = set()          # keys the new side adds (reported, not a difference)


def _diff(path: str, a, b, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in b:
                out.append(f"{path}.{k}: only in old")
            elif k not in a:
                ADDED.add(k)
            else:
                _diff(f"{path}.{k}", a[k], b[k], out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} vs {len(b)} elements")
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(f"{path}[{i}]", x, y, out)
    elif a != b and not (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b)):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
            out.append(f"{path}: {a!r} vs {b!r} (relative {rel:.1e})")
        else:
            out.append(f"{path}: {a!r} vs {b!r}")


def _expected(name: str, diff: str, expect: list[tuple[str, str, float]]) -> bool:
    """Whether any of the stated expectations covers ``diff`` within its tolerance (a difference
    one statement names but exceeds may still be within another's, e.g. a named metric's wider
    one beside ``*:*``)."""
    path = diff.split(": ", 1)[0]              # e.g. montecarlo.runs[3].metrics.cartesian_rms_m
    bare = re.sub(r"\[\d+\]$", "", path)       # a per-joint metric's element: step.metrics.overshoot_pct[2]
    if "relative" not in diff:
        return False
    rel = float(diff.rsplit("relative ", 1)[1].rstrip(")"))
    for exp_name, metric, tol in expect:
        on_metric = (metric == "*" or bare.endswith(f".{metric}") or f".{metric}." in path
                     or path.endswith(f"[{metric}]"))
        if exp_name in ("*", name) and on_metric and rel <= tol:
            return True
    return False


def compare(name: str, old: Path, new: Path) -> list[str]:
    diffs: list[str] = []
    so = json.loads((old / name / "summary.json").read_text())
    sn = json.loads((new / name / "summary.json").read_text())
    if "runs" in so:                                    # a study
        keep = ("run", "seed", "ok", "failed_at_s", "link_scales", "metrics")
        _diff(f"{name}.runs", [{k: r.get(k) for k in keep} for r in so["runs"]],
              [{k: r.get(k) for k in keep} for r in sn["runs"]], diffs)
        _diff(f"{name}.percentiles", so.get("percentiles"), sn.get("percentiles"), diffs)   # (a sweep has none)
        return diffs
    co = {c["name"]: c for c in so["cases"]}
    cn = {c["name"]: c for c in sn["cases"]}
    if list(co) != list(cn):
        diffs.append(f"{name}: cases {list(co)} vs {list(cn)}")
    for case in co:
        if case not in cn:
            continue
        for key in ("ok", "error", "metrics"):
            _diff(f"{name}/{case}.{key}", co[case][key], cn[case][key], diffs)
        fo, fn = co[case]["files"]["data"], cn[case]["files"]["data"]
        with np.load(old / name / Path(fo).name) as a, np.load(new / name / Path(fn).name) as b:
            if sorted(a.files) != sorted(b.files):
                diffs.append(f"{name}/{case}.npz: arrays {sorted(a.files)} vs {sorted(b.files)}")
            for k in sorted(set(a.files) & set(b.files)):
                x, y = a[k], b[k]
                if x.shape != y.shape or x.dtype != y.dtype:
                    diffs.append(f"{name}/{case}.npz[{k}]: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
                elif x.tobytes() != y.tobytes():
                    with np.errstate(invalid="ignore"):
                        d = np.nanmax(np.abs(x.astype(float) - y.astype(float)))
                    n = int(np.sum(x.view(np.uint8).reshape(x.size, -1) != y.view(np.uint8).reshape(y.size, -1))
                            if x.size else 0)
                    with np.errstate(invalid="ignore"):
                        scale = max(float(np.nanmax(np.abs(x.astype(float)))), 1e-300) if x.size else 1.0
                    diffs.append(f"{name}/{case}.npz[{k}]: {n} bytes differ, max abs difference {d:.3g} "
                                 f"(relative {d / scale:.1e})")
    return diffs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", help="the commit to compare against (e.g. HEAD~3)")
    ap.add_argument("--only", default="", help="comma-separated experiment names (default: all shipped)")
    ap.add_argument("--cache", type=Path, default=None, help="keep and reuse the old side's outputs here")
    ap.add_argument("--expect", action="append", default=[], metavar="EXPERIMENT:METRIC:MAX_RELATIVE",
                    help="a known difference, allowed up to that relative size")
    args = ap.parse_args()
    expect = []
    for item in args.expect:
        exp_name, metric, tol = item.split(":")
        expect.append((exp_name, metric, float(tol)))
    with tempfile.TemporaryDirectory(prefix="afismc-identity-") as tmp:
        tmp = Path(tmp)
        sha = export(args.old, tmp / "old")
        names = args.only.split(",") if args.only else experiments(tmp / "old")
        cache = args.cache / sha if args.cache else tmp / "old-runs"
        todo = [n for n in names if not (cache / n / "summary.json").exists()]
        print(f"old {sha[:10]}: running {len(todo)} of {len(names)} experiments (cache {cache})", flush=True)
        walls_old = run_side(tmp / "old", todo, cache)
        print("new (working tree): running", len(names), "experiments", flush=True)
        walls_new = run_side(ROOT, names, tmp / "new-runs")
        failed = within = 0
        for name in names:
            diffs = compare(name, cache, tmp / "new-runs")
            known = [d for d in diffs if _expected(name, d, expect)]
            diffs = [d for d in diffs if d not in known]
            w = f"(old {walls_old[name]:.1f} s, " if name in walls_old else "(old cached, "
            w += f"new {walls_new[name]:.1f} s)"
            verdict = "DIFFERENT" if diffs else ("identical" if not known else "expected")
            print(f"{verdict:9s}  {name} {w}")
            for d in diffs[:20]:
                print("    " + d)
            if len(diffs) > 20:
                print(f"    ... and {len(diffs) - 20} more")
            if known:
                worst = max(float(d.rsplit("relative ", 1)[1].rstrip(")")) for d in known)
                print(f"    {len(known)} expected differences (--expect), the largest {worst:.1e} relative")
            failed += bool(diffs)
            within += bool(known) and not diffs
    if ADDED:
        print("keys the new side adds (not compared): " + ", ".join(sorted(ADDED)))
    print(f"{len(names) - failed - within} of {len(names)} experiments identical to {sha[:10]} bit for bit, "
          f"{within} within the stated tolerances (--expect), {failed} different")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
