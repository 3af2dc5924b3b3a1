"""A study's table: one Parquet row per run, written chunk by chunk, read back whole or by query.

``runs/<study>/table/chunk-NNNNNN.parquet`` holds the runs of one chunk of the plan
(:meth:`afismc.studies.sweep.StudyPlan.chunks`); each file is written to a temporary name and renamed
into place when complete, so a file that exists is whole.  ``runs/<study>/study.json`` (the
manifest) names the plan's fingerprint, chunking and versions; a study is resumed only into a
table whose manifest matches.  Columns:

=================================================  ==========================================================
``run``, ``cell``, ``k``, ``seed``                 run index, cell index, seed index in the cell, seed
a column per sweep axis                            the run's level: an axis of named levels (e.g.
                                                   ``reference``) its label; a grid axis (a dotted key) its
                                                   value, typed (float64, int64, bool, string, list of
                                                   float64), named with dots as ``__``
                                                   (``uncertainty__param_delta``), and its label in
                                                   ``<column>_label``; ``study.json``'s ``columns`` says
                                                   which is which
``link_scales``                                    list: the drawn factor on each link's mass and inertia
``disturbance_amplitude_nm``                       list: the drawn d(t) amplitude per joint, N m
every metric of :data:`afismc.sim.metrics.ONLINE`  a number, or a list per joint (``*_per_joint_*`` and a
                                                   step's ``rise_time_s`` ... ``undershoot_pct``, null where
                                                   a joint does not step)
``ok``, ``failed_at_s``, ``error``                 outcome: diverged runs have ok false, the time, the reason
=================================================  ==========================================================

A table survives an upgrade of afismc: a chunk written by an older version, before a metric was
added, is read with the columns it has (the new metric null in its rows; run the study with
``--fresh`` to compute it for every run), and a study resumes or grows around it.
``study.json``'s ``chunks`` names the version (and commit) that wrote each chunk.

Every file carries the study's fingerprint (of the whole plan, which ``study.json`` holds), its
kind, template, seeds per cell, cell count and versions in its schema metadata (``afismc.studies.study``).
Query it with DuckDB::

    duckdb.sql("select controller, quantile_cont(rms_rad, 0.95) from 'runs/claims/table/*.parquet' "
               "group by controller")
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from afismc.errors import ConfigError
from afismc.files import atomic, strict_json
from afismc.logs.runinfo import provenance
from afismc.sim.metrics import ONLINE, ONLINE_PER_JOINT
from afismc.sim.results import BatchResult
from afismc.studies.sweep import StudyPlan

PER_JOINT = ONLINE_PER_JOINT
SCALARS = tuple(k for k in ONLINE if k not in PER_JOINT)


def axis_type(values) -> pa.DataType:
    """The Arrow type of a grid axis' levels: bool, int64, float64 (numbers), string, a list of
    float64 (lists of numbers); anything else is its JSON text (string)."""
    def num(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.int64()
    if all(num(v) for v in values):
        return pa.float64()
    if all(isinstance(v, str) for v in values):
        return pa.string()
    if all(isinstance(v, list) and all(num(x) for x in v) for v in values):
        return pa.list_(pa.float64())
    return pa.string()


def _typed(value, tp: pa.DataType):
    if tp == pa.float64():
        return float(value)
    if tp == pa.list_(pa.float64()):
        return [float(x) for x in value]
    if tp == pa.string() and not isinstance(value, str):
        return json.dumps(value, sort_keys=True)
    return value


def axis_columns(plan: StudyPlan) -> dict:
    """Which column is which, per axis (written to study.json): the values' column and type, the
    labels' column."""
    return {a.name: {"column": a.column, "type": str(pa.string() if a.values is None else axis_type(a.values)),
                     "label_column": a.label_column} for a in plan.axes}


def base_fields() -> list[pa.Field]:
    """Every chunk's columns besides its axes' (a chunk's footer, which Parquet does not checksum,
    is checked against them on every read)."""
    return [pa.field("run", pa.int64()), pa.field("cell", pa.int32()), pa.field("k", pa.int32()),
            pa.field("seed", pa.int64()), pa.field("link_scales", pa.list_(pa.float64())),
            pa.field("disturbance_amplitude_nm", pa.list_(pa.float64()))] + \
        [pa.field(k, pa.float64()) for k in SCALARS] + [pa.field(k, pa.list_(pa.float64())) for k in PER_JOINT] + \
        [pa.field("ok", pa.bool_()), pa.field("failed_at_s", pa.float64()), pa.field("error", pa.string())]


def schema(plan: StudyPlan, writer: dict | None = None) -> pa.Schema:
    """The chunks' schema; its metadata names the plan and ``writer``, the provenance of the
    version that computed the rows (this one by default)."""
    base = {f.name: f for f in base_fields()}
    fields = [base[k] for k in ("run", "cell", "k", "seed")]
    for a in plan.axes:
        if a.values is None:
            fields.append(pa.field(a.column, pa.string()))
        else:
            fields += [pa.field(a.column, axis_type(a.values)), pa.field(a.label_column, pa.string())]
    fields += [f for f in base_fields() if f.name not in ("run", "cell", "k", "seed")]
    plan_data = plan.fingerprint_data()                  # the whole plan is in study.json; a chunk names it
    meta = {"afismc.studies.study": json.dumps({"experiment": plan.experiment, "fingerprint": plan.fingerprint(),
                                        "plan": {k: plan_data[k] for k in ("kind", "template", "runs", "seed")}
                                        | {"cells": len(plan.cells)},
                                        "provenance": provenance() if writer is None else writer})}
    return pa.schema(fields, metadata=meta)


def plan_axes(plan: StudyPlan) -> tuple[str, ...]:
    """The axis columns of ``plan``'s chunks (values and labels)."""
    return tuple(c for a in plan.axes for c in (a.column, a.label_column) if c)


def run_columns(plan: StudyPlan, runs) -> dict:
    """The columns that say which runs these are: ``run``, ``cell``, ``k`` and every axis' (its
    labels, and a grid axis' typed values)."""
    idx = np.asarray(list(runs), dtype=np.int64)
    cols: dict[str, object] = {"run": idx, "cell": idx // plan.runs, "k": idx % plan.runs}
    levels = [plan.cell_levels[i // plan.runs] for i in idx]
    for n, a in enumerate(plan.axes):
        cols[a.label_column] = [a.labels[lv[n]] for lv in levels]
        if a.values is not None:
            tp = axis_type(a.values)
            cols[a.column] = [_typed(a.values[lv[n]], tp) for lv in levels]
    return cols


def chunk_table(plan: StudyPlan, runs, res: BatchResult) -> pa.Table:
    """The rows of one chunk's runs from their batch result."""
    cols = run_columns(plan, runs) | {"seed": [c.seed for c in res.cases]}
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
    """Write a chunk's file whole or not at all (a temporary name, then a rename), each data page
    with its CRC (Parquet's page checksums), which every read of the package verifies."""
    with atomic(path) as tmp:
        pq.write_table(table, tmp, write_page_checksum=True)


#: the columns every chunk of every version has; the metric columns may be fewer in a chunk an older
#: version wrote (a metric added since is null in its rows)
CORE = ("run", "cell", "k", "seed", "link_scales", "disturbance_amplitude_nm", "ok", "failed_at_s", "error")
METRICS = SCALARS + PER_JOINT


def read_chunk(path: Path, columns: list[str] | None = None, axes: tuple[str, ...] = ()) -> pa.Table:
    """A chunk's rows, its page checksums verified; a damaged, cut or empty file is a ConfigError
    naming it (its runs run again once it is removed).  ``axes``: the plan's axis columns.  A chunk
    an older version wrote, without a metric added since, is not damaged: that metric's column is
    null in its rows.  Every other column must be there with its type, and no column may be one the
    study does not know (a name changed by a flipped bit, say)."""
    try:
        present = pq.read_schema(path).names
        want = None if columns is None else [c for c in columns if c in present]
        table = pq.read_table(path, columns=want, page_checksum_verification=True)
    except (OSError, pa.ArrowException) as exc:
        table, why = None, str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    else:
        wrong = [f.name for f in base_fields() if (columns is None or f.name in columns)
                 and ((f.name not in table.schema.names and f.name in CORE)
                      or (f.name in table.schema.names and table.schema.field(f.name).type != f.type))]
        known = {f.name for f in base_fields()} | set(axes)
        wrong += [c for c in present if c not in known] + [c for c in axes if c not in present]
        why = f"column {wrong[0]!r} missing, unknown or of another type" if wrong else ""
    if why:
        raise ConfigError(f"{path}: a damaged study chunk ({why}); remove it and run the study again to rerun its "
                          "runs, or run with --fresh")
    return _with_metrics(table, columns)


def _with_metrics(table: pa.Table, columns: list[str] | None) -> pa.Table:
    """``table`` with a null column for each metric it lacks (of those asked for), in schema order."""
    fields = {f.name: f for f in base_fields()}
    for name in METRICS:
        if name not in table.schema.names and (columns is None or name in columns):
            table = table.append_column(fields[name], pa.nulls(table.num_rows, fields[name].type))
    return table


def chunk_version(path: Path) -> dict:
    """Who wrote a chunk (its schema metadata's provenance): afismc's version and git commit."""
    try:
        meta = pq.read_schema(path).metadata or {}
        prov = json.loads(meta[b"afismc.studies.study"]).get("provenance", {})
    except (OSError, KeyError, ValueError, pa.ArrowException):
        prov = {}
    return {"afismc_version": prov.get("afismc_version", "unknown"), "git_commit": prov.get("git_commit", "unknown")}


def manifest(plan: StudyPlan, chunks: dict[str, dict] | None = None) -> dict:
    """``study.json``: the plan, its fingerprint and columns, the provenance of the version writing
    it, and ``chunks``: each chunk file's writer (:func:`chunk_version`; chunks of several versions
    may make one table)."""
    return {"experiment": plan.experiment, "fingerprint": plan.fingerprint(), "n_runs": plan.n_runs,
            "chunk_runs": plan.chunk_runs, "n_chunks": len(plan.chunks()), "columns": axis_columns(plan),
            "plan": plan.fingerprint_data(), "provenance": provenance(), "chunks": dict(sorted((chunks or {}).items()))}


def chunk_versions(table_dir: Path) -> dict[str, dict]:
    """file name -> :func:`chunk_version` of every chunk in ``table_dir``."""
    return {f.name: chunk_version(f) for f in sorted(Path(table_dir).glob("chunk-*.parquet"))}


def _differences(old, new, path: str = "") -> list[str]:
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


#: what a user sets, before what follows from it (cells from the axes, chunking from the run count)
_KEY_ORDER = ("files", "runs", "seed", "axes", "template", "kind", "format", "cells", "chunk_runs")


def _ordered(diffs: list[str]) -> list[str]:
    def rank(d):
        key = d.split(":", 1)[0].split(".", 1)[0].split("[", 1)[0]
        return _KEY_ORDER.index(key) if key in _KEY_ORDER else len(_KEY_ORDER)
    return sorted(diffs, key=rank)


def chunk_fingerprint(path: Path) -> str | None:
    """The plan fingerprint a chunk file carries in its schema metadata (None: not an afismc chunk)."""
    try:
        meta = pq.read_schema(path).metadata or {}
        return json.loads(meta[b"afismc.studies.study"])["fingerprint"]
    except (OSError, KeyError, ValueError, pa.ArrowException):
        return None


def done_runs(out: Path, plan: StudyPlan, fresh: bool) -> tuple[set[int], int]:
    """(the runs ``out``'s table already holds for this plan, the number of its chunk files): none if
    ``fresh`` or new.  A table made by a plan whose every run is a run of this one (more seeds, more
    levels) grows into it (:func:`grow`); any other table is an error naming what differs, the key the
    user changed first (never silently replaced); so is a chunk file that is not this plan's."""
    path = out / "study.json"
    table_dir = out / "table"
    if (out / ".table.grow").exists() or (out / ".table.old").exists() or (table_dir / "READY").exists():
        with table_lock(out, exclusive=True):   # a growth cut off: completed or undone
            _finish_grow(out, path)
    chunks = sorted(table_dir.glob("chunk-*.parquet")) if table_dir.exists() else []
    if not fresh and not path.exists() and chunks:
        raise ConfigError(f"{out}: holds a study table without its manifest (study.json); run with --fresh to "
                          "replace it, or --out elsewhere")
    if fresh or not path.exists():
        for f in chunks:
            f.unlink()
        return set(), 0
    old = read_manifest(out)
    if old.get("fingerprint") != plan.fingerprint() and not grow(out, plan, old):
        diffs = _ordered(_differences(old.get("plan", {}), plan.fingerprint_data()))
        changed = [d.split(":", 1)[0][len("files."):] for d in diffs if d.startswith("files.")]
        if changed:
            raise ConfigError(f"{out}: holds a study made with other contents of {changed[0]}"
                              + (f" (and {len(changed) - 1} more files)" if len(changed) > 1 else "")
                              + ": the file changed since (or was not hashed by the version that ran it), and "
                              "one table would mix two versions of it. Run with --fresh to redo the study with "
                              "the file as it is, restore the file, or --out elsewhere")
        raise ConfigError(f"{out}: holds a study made by another config, which this one does not extend (more "
                          f"seeds or more levels would grow it); it differs in {len(diffs)} place(s), first "
                          f"{'; '.join(diffs[:3])}. Run with --fresh to replace it, or --out elsewhere")
    fp, done = plan.fingerprint(), set[int]()
    files = sorted(table_dir.glob("chunk-*.parquet"))
    for f in files:
        runs = read_chunk(f, axes=plan_axes(plan)).column("run").to_pylist() if chunk_fingerprint(f) == fp else None
        if runs is None or not runs or done & set(runs) or not all(0 <= i < plan.n_runs for i in runs):
            raise ConfigError(f"{f}: not a chunk of this study (another study's, a stray copy, or damaged); allowed "
                              f"in {table_dir}: the chunks of plan {fp[:12]}, each run once; remove it, or run with "
                              "--fresh to start over")
        done |= set(runs)
    return done, (int(files[-1].stem.split("-")[1]) + 1) if files else 0


def grow(out: Path, plan: StudyPlan, old: dict) -> bool:
    """Grow a finished or partial table into ``plan`` when every run it holds is a run of ``plan``
    (the same kind, template, study seed and cell configs, a cell written by an older version read
    as this version builds it; more seeds per cell or more cells, or none): each
    old chunk is rewritten as a chunk of the new plan, its rows renumbered (the same runs: run k of
    a cell has the same seed and config), and the missing runs are left to run.  The new table is
    built beside the old one and swapped in with its manifest, so an interrupted growth leaves the
    old table or the new one, never a mix.  False: it cannot grow."""
    was, now = old.get("plan", {}), plan.fingerprint_data()
    if any(was.get(k) != now[k] for k in ("format", "kind", "template", "seed")) or "cells" not in was:
        return False
    had, has = was.get("files", {}), now.get("files", {})
    if any(has.get(f) != d for f, d in had.items()) or (has and not had):
        return False                   # a file the old runs read has changed (or was never hashed)
    where = {json.dumps(c, sort_keys=True): i for i, c in enumerate(now["cells"])}
    old_runs = int(was["runs"])
    cells_now = [_as_this_version(c) for c in was["cells"]]
    files = sorted((out / "table").glob("chunk-*.parquet"))
    if any(chunk_fingerprint(f) != old.get("fingerprint") for f in files):
        return False
    new_dir = out / ".table.grow"
    shutil.rmtree(new_dir, ignore_errors=True)
    new_dir.mkdir()
    for f in files:
        rows = read_chunk(f, axes=tuple(c for a in old.get("columns", {}).values()
                                        for c in (a["column"], a["label_column"]) if c))
        runs = []
        for run in rows.column("run").to_pylist():
            cell, k = divmod(run, old_runs)
            new_cell = where.get(cells_now[cell])
            if new_cell is None or k >= plan.runs:
                shutil.rmtree(new_dir)
                return False                                 # an old run the new plan does not have
            runs.append(new_cell * plan.runs + k)
        write_chunk(_renumbered(plan, runs, rows), new_dir / f.name)
    (new_dir / "READY").write_text(plan.fingerprint())
    with table_lock(out, exclusive=True):       # readers see the old study or the grown one
        write_manifest(out, plan, {f.name: chunk_version(f) for f in files})
        _finish_grow(out, out / "study.json")
    return True


def _as_this_version(cell: dict) -> str | None:
    """An old plan's cell as this version writes it: built again (keys added since take their
    defaults, which keep the old behaviour: the project's rule for a new key), as JSON; None when
    this version cannot build it.  So a table made before a config key was added grows and resumes
    into the same study, its rows kept."""
    from afismc.config import to_dict
    from afismc.sim.case import case_from_dict

    try:
        return json.dumps(to_dict(case_from_dict({}, cell)), sort_keys=True)
    except ConfigError:
        return None


def _renumbered(plan: StudyPlan, runs: list[int], old: pa.Table) -> pa.Table:
    """Old rows as the rows of ``runs`` of ``plan``: its run, cell, k and axis columns, its schema."""
    meta = json.loads((old.schema.metadata or {}).get(b"afismc.studies.study", b"{}"))
    sch = schema(plan, meta.get("provenance"))          # the rows keep the version that computed them
    fresh = run_columns(plan, runs)
    return pa.table({f.name: fresh[f.name] if f.name in fresh else old.column(f.name) for f in sch}, schema=sch)


def write_manifest(out: Path, plan: StudyPlan, chunks: dict[str, dict] | None = None) -> None:
    _lock_file(out)                              # (readers find it from the first manifest on)
    strict_json(out / "study.json", manifest(plan, chunks))


#: the lock a growth holds while it swaps the table and its manifest, and readers hold while they
#: read them together (``flock``: shared for readers, exclusive for the swap; the kernel drops it
#: with its process)
TABLE_LOCK = ".afismc.table.lock"


def _lock_file(out: Path) -> int:
    """The study folder's table lock, opened (created if missing), its descriptor."""
    return os.open(Path(out) / TABLE_LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)


@contextlib.contextmanager
def table_lock(out: Path, exclusive: bool = False):
    """Hold ``out``'s table lock: ``exclusive`` while a growth replaces the table and the manifest,
    shared while a reader reads both, so a reader sees the old study or the grown one, never the
    new manifest beside the old chunks or no table at all (read as damage before).  A reader of
    a folder without the lock file (written by an older version, or read-only) reads unlocked,
    and never creates it."""
    import fcntl

    path = Path(out) / TABLE_LOCK
    try:
        fd = _lock_file(out) if exclusive else os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        if exclusive:
            raise
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)


def _finish_grow(out: Path, manifest_path: Path) -> None:
    """Complete or undo a growth that was cut off (see :func:`grow`)."""
    new_dir, old_dir, table_dir = out / ".table.grow", out / ".table.old", out / "table"
    ready = new_dir / "READY"
    if ready.exists() and manifest_path.exists() and \
            json.loads(manifest_path.read_text()).get("fingerprint") == ready.read_text():
        if table_dir.exists():
            shutil.rmtree(old_dir, ignore_errors=True)
            os.replace(table_dir, old_dir)
        os.replace(new_dir, table_dir)
    (table_dir / "READY").unlink(missing_ok=True)
    shutil.rmtree(new_dir, ignore_errors=True)
    if table_dir.exists():
        shutil.rmtree(old_dir, ignore_errors=True)
    elif old_dir.exists():
        os.replace(old_dir, table_dir)


def read_manifest(out: Path) -> dict:
    """A study folder's ``study.json``; unreadable (empty, cut, not UTF-8, not JSON) is a
    ConfigError naming it."""
    path = Path(out) / "study.json"
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{path}: the study's manifest is damaged ({type(exc).__name__}: {exc}); run the study "
                          "with --fresh to rebuild it") from None
    if not isinstance(data, dict) or not isinstance(data.get("fingerprint"), str):
        raise ConfigError(f"{path}: not a study manifest (no fingerprint); run the study with --fresh to rebuild it")
    return data


def read(out: Path, columns: list[str] | None = None) -> pa.Table:
    """The whole table of a study folder (its chunks in run order), every chunk checked against the
    manifest (its plan's fingerprint, its runs in range, each run once) and its page checksums;
    under the table's shared lock (:func:`table_lock`), so never in the middle of a growth."""
    with table_lock(out):
        return _read(out, columns)


def _read(out: Path, columns: list[str] | None) -> pa.Table:
    files = sorted((out / "table").glob("chunk-*.parquet"))
    if not files:
        raise FileNotFoundError(f"{out}: no study table (table/chunk-*.parquet)")
    man = read_manifest(out)
    for f in files:
        if chunk_fingerprint(f) != man["fingerprint"]:
            raise ConfigError(f"{f}: not a chunk of the study {out / 'study.json'} describes (plan "
                              f"{man['fingerprint'][:12]}): another study's, a stray copy or damaged; remove it")
    axes = tuple(c for a in man.get("columns", {}).values() for c in (a["column"], a["label_column"]) if c)
    parts = [read_chunk(f, None if columns is None else sorted({"run", *columns}), axes) for f in files]
    order = parts[0].schema.names
    table = pa.concat_tables([t.select(order) for t in parts]).sort_by("run")
    runs = table.column("run").to_numpy()
    if len(np.unique(runs)) != len(runs) or runs.min() < 0 or runs.max() >= int(man.get("n_runs", 0)):
        raise ConfigError(f"{out / 'table'}: its chunks hold a run twice or a run the manifest does not plan "
                          f"(0..{int(man.get('n_runs', 0)) - 1}); rerun the study with --fresh")
    return table if columns is None else table.select(columns)
