"""Running a study (a Monte Carlo or a sweep) chunk by chunk into its table, and summarising it.

A study's plan (:mod:`afismc.studies.sweep`) is cut into chunks of runs; each chunk runs through
:func:`afismc.sim.simulate.run_batch` (the one compiled tick, one run per core at a time, metrics
accumulated online) and is written as one Parquet file of the table (:mod:`afismc.studies.table`) before
the next starts, so memory stays flat in the run count and a killed study resumes after its last
finished chunk with nothing lost (the same command again; ``--fresh`` starts over).  The summary
(``summary.json``) and the histogram are computed from the table.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np

from afismc import interrupts
from afismc.config import to_dict
from afismc.files import FolderLock, strict_json
from afismc.plots import save_png
from afismc.sim.metrics import ALL_METRICS, SATURATED_FRACTION
from afismc.sim.simulate import run_batch
from afismc.studies import table as tbl
from afismc.studies.sweep import MonteCarloConfig, StudyPlan, SweepConfig, montecarlo_plan, run_seed, sweep_plan

#: per-run metrics of a study's summary (names and meanings of :mod:`afismc.sim.metrics`)
RUN_METRICS = {k: ALL_METRICS[k] for k in ("rms_rad", "max_abs_error_rad", "iae_rad_s", "itae_rad_s2",
                                            "control_energy_nm2_s", "saturation_fraction", "cartesian_rms_m",
                                            "ise_rad2_s", "chattering_nm_per_s")}
PERCENTILES = (5, 25, 50, 75, 95)
#: summary.json lists every run (seed, draws, metrics) up to this many runs; the table has them all
SUMMARY_RUNS_MAX = 10_000

__all__ = ["MonteCarloConfig", "SweepConfig", "StudyPlan", "run_seed", "montecarlo_plan", "sweep_plan",
           "run_plan", "run_study", "summarize", "RUN_METRICS"]


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB: Linux's VmHWM (``/proc/self/status``, kB),
    the high-water mark of this program's own memory since it started.  Not ``getrusage``'s
    ``ru_maxrss``, which Linux carries across ``exec`` from the process that forked it: a study
    started by a 1.6 GB Python process reported 1.6 GB (measured; the bench's studies read the
    bench's own peak so).  Elsewhere: ``ru_maxrss`` (KiB on Linux, bytes on macOS)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2.0 ** 20 if sys.platform == "darwin" else peak / 1024.0


def run_plan(plan: StudyPlan, out: Path, *, fresh: bool = False, progress=None, runner=None) -> dict:
    """Run the chunks of ``plan`` that ``out``'s table lacks; returns timing facts.

    ``runner(plan, chunks, on_chunk)`` runs a list of (j, runs) chunks and calls
    ``on_chunk(j, batch_result)`` as each finishes (default: here, chunk after chunk).
    """
    out = Path(out)
    table_dir = out / "table"
    done, n_files = tbl.done_runs(out, plan, fresh)
    table_dir.mkdir(parents=True, exist_ok=True)
    versions = tbl.chunk_versions(table_dir)          # chunks kept from earlier runs, maybe another version's
    strict_json(out / "study.json", tbl.manifest(plan, versions))
    pending = [i for i in range(plan.n_runs) if i not in done]      # chunked as plan.chunks() when fresh
    c = plan.chunk_runs
    chunks = [(n_files + m, pending[a:a + c]) for m, a in enumerate(range(0, len(pending), c))]
    runs_of = dict(chunks)
    steps = [cell.n_steps for cell in plan.cells]            # per cell
    total = sum(steps) * plan.runs
    finished = [sum(steps[i // plan.runs] for i in done)]
    t0 = time.perf_counter()

    def on_chunk(j, res) -> None:
        path = tbl.chunk_path(table_dir, j)
        tbl.write_chunk(tbl.chunk_table(plan, runs_of[j], res), path)
        versions[path.name] = tbl.chunk_version(path)
        strict_json(out / "study.json", tbl.manifest(plan, versions))
        finished[0] += sum(steps[i // plan.runs] for i in runs_of[j])
        if progress is not None:
            progress(finished[0], total)

    (runner or run_local)(plan, chunks, on_chunk, lambda k: progress and progress(finished[0] + k, total))
    return {"wall_seconds": time.perf_counter() - t0, "chunks": n_files + len(chunks), "chunks_run": len(chunks),
            "chunks_resumed": n_files, "runs_resumed": len(done), "chunk_runs": plan.chunk_runs,
            "engine": "local" if runner is None else getattr(runner, "engine", "custom"),
            "engine_startup_s": getattr(runner, "startup_s", 0.0)}


def run_local(plan: StudyPlan, chunks, on_chunk, tick=None) -> None:
    """The local engine: each chunk on this machine's cores (``plan.threads``), one after another."""
    for j, runs in chunks:
        interrupts.check()
        cases = [plan.case(i) for i in runs]
        res = run_batch(cases, threads=plan.threads, progress=(lambda k, n: tick(k)) if tick else None)
        on_chunk(j, res)


def run_study(plan: StudyPlan, out_root: Path = Path("runs"), *, fresh: bool = False, progress=None,
              runner=None, description: str = "") -> dict:
    """Run a study into ``<out_root>/<experiment>/`` and write its summary.json (and histogram)."""
    out = Path(out_root) / plan.experiment
    with FolderLock(out):
        (out / "summary.json").unlink(missing_ok=True)      # written again when the table is whole
        timing = run_plan(plan, out, fresh=fresh, progress=progress, runner=runner)
        summary = summarize(plan, tbl.read(out, summary_columns(plan)), timing, description)
        files = {"summary": str(out / "summary.json"), "table": str(out / "table"),
                 "manifest": str(out / "study.json")}
        files["histogram"] = str(_histogram(summary, tbl.read(out, ["cell", "rms_rad", "max_abs_error_rad", "ok"]),
                                            out / "histogram.png"))
        summary["files"] = files
        strict_json(out / "summary.json", summary)
    return summary


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _percentiles(v: np.ndarray) -> dict | None:
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    return ({f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
            | {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())})


#: the columns of every run's row that the listed runs of a summary show (SUMMARY_RUNS_MAX)
_RUN_LIST_COLUMNS = ("run", "seed", "failed_at_s", "link_scales", "rms_per_joint_rad")


def summary_columns(plan: StudyPlan) -> list[str]:
    """The table columns :func:`summarize` reads: ok, cell and the metrics, and those of the
    listed runs only where the study has at most SUMMARY_RUNS_MAX runs (a Monte Carlo of 10^6
    runs is summarised from 11 numeric columns, never from its per-joint lists)."""
    return ["ok", "cell", *RUN_METRICS, *(_RUN_LIST_COLUMNS if _lists_runs(plan) else ())]


def _lists_runs(plan: StudyPlan) -> bool:
    """Whether a study's summary lists its runs: at most SUMMARY_RUNS_MAX of them planned (one
    rule for what is read and what is written, whatever part of the table has run)."""
    return len(plan.cells) * plan.runs <= SUMMARY_RUNS_MAX


def _floats(column) -> np.ndarray:
    """A table column as float64, nulls as NaN (Arrow's own conversion, no Python objects)."""
    return np.asarray(column.to_numpy(zero_copy_only=False), dtype=float)


def _ok_and_cell(table) -> tuple[np.ndarray, np.ndarray]:
    """Each run's ok flag and cell index, as numpy arrays (Arrow's own conversion)."""
    return (np.asarray(table.column("ok").to_numpy(zero_copy_only=False), dtype=bool),
            np.asarray(table.column("cell").to_numpy(zero_copy_only=False)))


def summarize(plan: StudyPlan, table, timing: dict, description: str = "") -> dict:
    """summary.json of a study from its table (at least :func:`summary_columns`): per cell (and,
    for a Monte Carlo, overall) the percentiles of every metric, the runs (up to
    SUMMARY_RUNS_MAX), config and timing.  The metrics are read column by column into numpy
    (memory: 8 bytes a run and metric), not row by row into Python.  ``make bench`` measures it
    alone on tables of 2 x 10^4 to 10^6 runs (``bench/results.md``: what it adds to the process's
    peak beyond the table read)."""
    ok, cell = _ok_and_cell(table)
    metric = {k: _floats(table.column(k)) for k in RUN_METRICS}
    n = len(ok)
    saturated = np.nan_to_num(metric["saturation_fraction"]) > SATURATED_FRACTION
    cells = []
    for c, case in enumerate(plan.cells):
        sel = cell == c
        cells.append({"cell": c, "name": case.name, "levels": plan.labels(c * plan.runs), "runs": int(sel.sum()),
                      "failed": int((~ok & sel).sum()), "saturated": int((ok & sel & saturated).sum()),
                      "percentiles": {k: _percentiles(metric[k][sel & ok]) for k in RUN_METRICS}})
    steps_total = sum(c.n_steps for c in plan.cells) * plan.runs
    out = {"experiment": plan.experiment, "description": description,
           "study": {"kind": plan.kind, "template_case": plan.template, "runs_per_cell": plan.runs, "seed": plan.seed,
                     "cells": len(plan.cells), "runs": n, "failed": int((~ok).sum()),
                     "saturated": int((ok & saturated).sum()),
                     "axes": {a.name: list(a.labels) for a in plan.axes}, "peak_rss_mb": peak_rss_mb(), **timing,
                     "env_steps_per_s": steps_total * timing["chunks_run"] / max(timing["chunks"], 1)
                                        / max(timing["wall_seconds"], 1e-9)},
           "metric_units": RUN_METRICS, "cells": cells,
           "template_config": to_dict(plan.cells[0]) if len(plan.cells) == 1 else None}
    if plan.kind == "montecarlo":
        # what only a Monte Carlo has (its runs, seed, case, timing and failures are "study"'s)
        out["montecarlo"] = {"threads": plan.threads,
                             "sim_seconds_each": plan.cells[0].n_steps * plan.cells[0].control_period_s}
        out["percentiles"] = {k: _percentiles(metric[k][ok]) for k in RUN_METRICS}
    if _lists_runs(plan):
        cols = table.select(list(_RUN_LIST_COLUMNS)).to_pydict()
        out["runs"] = [{"run": int(cols["run"][i]), "seed": int(cols["seed"][i]), "ok": bool(ok[i]),
                        "failed_at_s": _finite(cols["failed_at_s"][i]), "link_scales": cols["link_scales"][i],
                        "metrics": {k: _finite(metric[k][i]) for k in RUN_METRICS}
                        | {"rms_per_joint_rad": cols["rms_per_joint_rad"][i]}} for i in range(n)]
    return out


def _histogram(summary: dict, table, path: Path) -> Path:
    """The RMS error's and max |e|'s distributions: one histogram of every run (a Monte Carlo, or a
    sweep of more than 12 cells, whose per-cell percentiles are in summary.json), or one outline per
    cell (a sweep of 2 to 12 cells), on log bins when the values span more than a decade."""
    from afismc.plots import subplots

    ok, cell = _ok_and_cell(table)
    cells = summary["cells"]
    per_cell = 1 < len(cells) <= 12
    fig, axes = subplots(1, 2, figsize=(11, 4.2))
    for ax, key, label in ((axes[0], "rms_rad", "joint RMS error (rad)"),
                           (axes[1], "max_abs_error_rad", "max |e| (rad)")):
        v = _floats(table.column(key))         # (columns to numpy, not to Python lists: 10^6 runs)
        good = ok & np.isfinite(v)
        lo, hi = (v[good].min(), v[good].max()) if good.any() else (0.0, 0.0)
        log = lo > 0 and hi > 10 * lo
        bins = np.geomspace(lo, hi, 41) if log else 40
        if per_cell:
            for c in cells:
                name = ", ".join(f"{k}={v}" for k, v in c["levels"].items()) or c["name"]
                ax.hist(v[good & (cell == c["cell"])], bins=bins, histtype="step", lw=1.2,
                        label=name if len(name) <= 60 else name[:58] + "..")
            ax.legend(fontsize=6)
        else:
            ax.hist(v[good], bins=bins, color="#4c72b0")
            for p in (5, 50, 95):
                if good.any():
                    x = np.percentile(v[good], p)
                    ax.axvline(x, color="k", ls="--" if p != 50 else "-", lw=0.8)
                    ax.text(x, ax.get_ylim()[1] * 0.95, f"p{p}", rotation=90, va="top", ha="right", fontsize=8)
        if log:
            from matplotlib.ticker import NullFormatter

            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
        else:
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 3))
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
    s = summary["study"]
    what = (f"{s['runs']} runs of {s['template_case']}" if len(cells) == 1
            else f"{s['runs']} runs in {len(cells)} cells"
            + ("" if per_cell else " (all runs; per cell: summary.json)"))
    fig.suptitle(f"{summary['experiment']}: {what}" + (f" ({s['failed']} diverged)" if s["failed"] else ""))
    fig.tight_layout()
    return save_png(fig, path, 110)
