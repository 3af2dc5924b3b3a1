"""A study's table: one Parquet row per run, written chunk by chunk, read back whole or by query.

``runs/<study>/table/chunk-NNNNNN.parquet`` holds the runs of one chunk of the plan
(:meth:`afismc.sweep.StudyPlan.chunks`); each file is written to a temporary name and renamed
into place when complete, so a file that exists is whole.  ``runs/<study>/study.json`` (the
manifest) names the plan's fingerprint, chunking and versions; a study is resumed only into a
table whose manifest matches.  Columns:

======================================  ====================================================
``run``, ``cell``, ``k``, ``seed``      run index, cell index, seed index in the cell, seed
one string column per sweep axis        the run's level (e.g. ``controller``, ``reference``)
``link_scales``                         list: the drawn factor on each link's mass and inertia
``disturbance_amplitude_nm``            list: the drawn d(t) amplitude per joint, N m
every metric of :data:`afismc.metrics.ONLINE`   a number, or a list per joint (``*_per_joint_*`` and a
                                        step's ``rise_time_s`` ... ``undershoot_pct``, null where a joint does
                                        not step)
``ok``, ``failed_at_s``, ``error``      outcome: diverged runs have ok false, the time, the reason
======================================  ====================================================

Every file carries the study's config, fingerprint and versions in its schema metadata
(``afismc.study``).  Query it with DuckDB::

    duckdb.sql("select controller, quantile_cont(rms_rad, 0.95) from 'runs/claims/table/*.parquet' "
               "group by controller")
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .config import ConfigError
from .files import atomic
from .logs.runinfo import provenance
from .metrics import ONLINE, ONLINE_PER_JOINT
from .results import BatchResult
from .sweep import StudyPlan

PER_JOINT = ONLINE_PER_JOINT
SCALARS = tuple(k for k in ONLINE if k not in PER_JOINT)


def schema(plan: StudyPlan) -> pa.Schema:
    fields = [pa.field("run", pa.int64()), pa.field("cell", pa.int32()), pa.field("k", pa.int32()),
              pa.field("seed", pa.int64())]
    fields += [pa.field(a.name, pa.string()) for a in plan.axes]
    fields += [pa.field("link_scales", pa.list_(pa.float64())),
               pa.field("disturbance_amplitude_nm", pa.list_(pa.float64()))]
    fields += [pa.field(k, pa.float64()) for k in SCALARS]
    fields += [pa.field(k, pa.list_(pa.float64())) for k in PER_JOINT]
    fields += [pa.field("ok", pa.bool_()), pa.field("failed_at_s", pa.float64()), pa.field("error", pa.string())]
    meta = {"afismc.study": json.dumps({"experiment": plan.experiment, "fingerprint": plan.fingerprint(),
                                        "plan": plan.fingerprint_data(), "provenance": provenance()})}
    return pa.schema(fields, metadata=meta)


def chunk_table(plan: StudyPlan, runs: range, res: BatchResult) -> pa.Table:
    """The rows of one chunk's runs from their batch result."""
    idx = np.arange(runs.start, runs.stop)
    cols = {"run": idx, "cell": idx // plan.runs, "k": idx % plan.runs,
            "seed": [c.seed for c in res.cases]}
    labels = [plan.labels(i) for i in idx]
    for a in plan.axes:
        cols[a.name] = [lab[a.name] for lab in labels]
    cols["link_scales"] = [list(map(float, x)) for x in res.link_scales]
    cols["disturbance_amplitude_nm"] = [list(map(float, x)) for x in res.disturbance_amplitude_nm]
    for k in SCALARS:
        cols[k] = [None if np.isnan(x) else float(x) for x in res.metrics[k]]
    for k in PER_JOINT:
        cols[k] = [None if np.isnan(row).all() else [None if np.isnan(x) else float(x) for x in row]
                   for row in res.metrics[k]]
    cols["ok"] = res.ok.tolist()
    cols["failed_at_s"] = [None if np.isnan(x) else float(x) for x in res.failed_at_s]
    cols["error"] = list(res.errors)
    return pa.table(cols, schema=schema(plan))


def chunk_path(table_dir: Path, j: int) -> Path:
    return table_dir / f"chunk-{j:06d}.parquet"


def write_chunk(table: pa.Table, path: Path) -> None:
    """Write a chunk's file whole or not at all (a temporary name, then a rename)."""
    with atomic(path) as tmp:
        pq.write_table(table, tmp)


def manifest(plan: StudyPlan) -> dict:
    return {"experiment": plan.experiment, "fingerprint": plan.fingerprint(), "n_runs": plan.n_runs,
            "chunk_runs": plan.chunk_runs, "n_chunks": len(plan.chunks()), "plan": plan.fingerprint_data(),
            "provenance": provenance()}


def _differences(old: dict, new: dict, path: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            out += _differences(old.get(k), new.get(k), f"{path}.{k}" if path else k)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        out = []
        for i, (a, b) in enumerate(zip(old, new)):
            out += _differences(a, b, f"{path}[{i}]")
        return out
    return [] if old == new else [f"{path}: {old!r} -> {new!r}"]


def done_chunks(out: Path, plan: StudyPlan, fresh: bool) -> set[int]:
    """The chunks already in ``out``'s table that this plan may keep: none if ``fresh`` or new;
    a table made by another plan is an error naming what differs (never silently replaced)."""
    path = out / "study.json"
    table_dir = out / "table"
    chunks = sorted(table_dir.glob("chunk-*.parquet")) if table_dir.exists() else []
    if not fresh and not path.exists() and chunks:
        raise ConfigError(f"{out}: holds a study table without its manifest (study.json); run with --fresh to "
                          "replace it, or --out elsewhere")
    if fresh or not path.exists():
        for f in chunks:
            f.unlink()
        return set()
    old = json.loads(path.read_text())
    if old.get("fingerprint") != plan.fingerprint():
        diffs = _differences(old.get("plan", {}), plan.fingerprint_data())
        raise ConfigError(f"{out}: holds a study made by another config; it differs in {len(diffs)} place(s), "
                          f"first {'; '.join(diffs[:3])}. Run with --fresh to replace it, or --out elsewhere")
    n = len(plan.chunks())
    return {j for j in range(n) if chunk_path(table_dir, j).exists()}


def read(out: Path, columns: list[str] | None = None) -> pa.Table:
    """The whole table of a study folder (its chunks in run order)."""
    files = sorted((out / "table").glob("chunk-*.parquet"))
    if not files:
        raise FileNotFoundError(f"{out}: no study table (table/chunk-*.parquet)")
    return pa.concat_tables([pq.read_table(f, columns=columns) for f in files])
