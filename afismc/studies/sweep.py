"""What a study runs: a grid of cells (a sweep) times seeds, each run a validated case.

An experiment file's ``[montecarlo]`` table is a study of one cell (the template case) run
``runs`` times; a ``[sweep]`` table is a grid::

    [sweep]
    runs = 3                          # seeds per cell
    seed = 0
    case = "AFISMC"                   # the template case (default: the first)
    [sweep.grid]                      # dotted config keys -> values (one axis each)
    controller = ["ismc", "afismc"]
    "uncertainty.param_delta" = [0.0, 0.1, 0.2]
    [[sweep.axes]]                    # an axis of named levels, each a partial case table
    name = "reference"
    [[sweep.axes.levels]]
    label = "circle fast"
    reference = { kind = "circle", period_s = 2.0 }

Every cell is the template case's table merged with one level of every axis (grid keys expand to
nested tables), validated by the loader before anything runs, so a bad key or value names the
file, the axis and the key.  Run k of every cell has the seed :func:`run_seed` (seed, k): the
cells of a sweep see the same draws (paired comparisons), and a Monte Carlo's run k is the
single run of the template with that seed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from afismc.config import build, param, to_dict
from afismc.errors import ConfigError
from afismc.sim.case import CaseConfig, case_from_dict, merge

#: the most cells a sweep may have and levels an axis may have, checked from the axes' lengths
#: before any cell is built: a plan lives whole in study.json (a cell's config is about 2 kB) and
#: every cell is validated when the file loads (about 1 ms a cell when cells share their plant)
MAX_CELLS = 20_000
MAX_LEVELS = 10_000
#: study columns no axis may be named like (an axis' column is its name with "." as "__")
RESERVED_AXES = ("run", "cell", "k", "seed", "ok", "error", "failed_at_s", "link_scales", "disturbance_amplitude_nm")

#: bump when the study table's layout changes (a study of another format is not resumed)
TABLE_FORMAT = 1


@dataclass(frozen=True)
class StudyKeys:
    """The keys a Monte Carlo and a sweep share (``runs`` is each one's own)."""
    seed: int = param(0, ge=0, doc="study seed; run k (of every cell) gets run_seed(seed, k)")
    case: str = param("", doc="name of the template case; empty = the file's first case")
    threads: int = param(0, ge=0, doc="threads for the runs; 0 = every core")
    chunk_runs: int = param(0, ge=0, le=100_000, doc="runs per table chunk (the unit of resume); 0 = "
                            "about 20 s of work each, derived from the run length")


@dataclass(frozen=True)
class MonteCarloConfig(StudyKeys):
    """A Monte Carlo study (an experiment file's ``[montecarlo]`` table): one cell, many seeds."""
    runs: int = param(1000, ge=1, le=1_000_000, doc="number of runs")


@dataclass(frozen=True)
class SweepConfig(StudyKeys):
    """A sweep (an experiment file's ``[sweep]`` table, without its grid and axes): cells x seeds."""
    runs: int = param(1, ge=1, le=1_000_000, doc="seeds per cell")


def run_seed(study_seed: int, k: int) -> int:
    """The seed of run k of a study (independent streams from one SeedSequence)."""
    return int(np.random.SeedSequence([int(study_seed), int(k)]).generate_state(1, np.uint32)[0])


@dataclass(frozen=True)
class Axis:
    """One dimension of a sweep, one label per level; a grid axis (a dotted config key) also keeps
    its levels' values, which the study table holds typed (:mod:`afismc.studies.table`)."""
    name: str
    labels: tuple[str, ...]
    values: tuple | None = None               # a grid axis' levels as given (numbers, strings, lists)

    @property
    def column(self) -> str:
        """The table column of the axis' values: the name with dots as double underscores
        (``uncertainty.param_delta`` -> ``uncertainty__param_delta``), which SQL takes unquoted."""
        return self.name.replace(".", "__")

    @property
    def label_column(self) -> str:
        """The column of the levels' labels: the value column itself for an axis of named levels,
        ``<column>_label`` beside a grid axis' typed values."""
        return self.column if self.values is None else self.column + "_label"


def named_files(case: CaseConfig) -> list[Path]:
    """The user's files a case reads, outside the package: the law's file (``file.py:Class``)
    and each arm's file (``plant.mjcf``, ``plant.urdf``, ``belief_model.mjcf``) with what it includes
    and meshes."""
    from afismc.robots.mjcf_files import mjcf_files
    from afismc.shipped import models_dir, package_dir

    out: list[Path] = []
    if ".py:" in case.controller:
        out.append(Path(case.controller.rpartition(":")[0]))
    for sub in (case.plant, case.belief_model):
        for key in ("mjcf", "urdf"):
            file = getattr(sub, key, "") if sub is not None else ""
            if file:
                out += mjcf_files(Path(file))
    ours = (package_dir().resolve(), models_dir().resolve())
    return [p for p in out if not any(p.resolve().is_relative_to(o) for o in ours)]


def file_digests(cells) -> dict[str, str]:
    """{path: SHA-256 of its bytes ("missing" if it cannot be read)} of every file the cells name
    (:func:`named_files`), each hashed once."""
    out: dict[str, str] = {}
    seen: set = set()
    for c in cells:
        key = (c.controller, getattr(c.plant, "mjcf", ""), getattr(c.plant, "urdf", ""),
               getattr(c.belief_model, "mjcf", ""))
        if key in seen:
            continue
        seen.add(key)
        for p in named_files(c):
            if str(p) not in out:
                try:
                    out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
                except OSError:
                    out[str(p)] = "missing"
    return dict(sorted(out.items()))


def data_fingerprint(data: dict) -> str:
    """sha256 of a plan's :meth:`StudyPlan.fingerprint_data` as stored (checkable before anything
    the data names is imported or built)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class StudyPlan:
    """Every run of a study, resolved: cells (validated cases), seeds per cell, chunking."""
    experiment: str
    kind: str                                  # "montecarlo" or "sweep"
    template: str                              # the template case's name
    axes: tuple[Axis, ...]
    cells: tuple[CaseConfig, ...]              # one per cell, in the order of cell_levels (seed: the template's)
    runs: int                                  # seeds per cell
    seed: int
    threads: int
    chunk_runs: int

    @functools.cached_property
    def cell_levels(self) -> tuple[tuple[int, ...], ...]:
        """Each cell's level index on every axis: the grid of the axes, the last axis fastest."""
        return tuple(itertools.product(*(range(len(a.labels)) for a in self.axes)))

    @property
    def n_runs(self) -> int:
        return len(self.cells) * self.runs

    def case(self, i: int) -> CaseConfig:
        """Run i (cell i // runs, seed index i % runs) as a case."""
        cell, k = divmod(int(i), self.runs)
        c = self.cells[cell]
        return dataclasses.replace(c, name=f"{c.name}#{k}", seed=run_seed(self.seed, k))

    def labels(self, i: int) -> dict[str, str]:
        """Run i's level on every axis."""
        cell = int(i) // self.runs
        return {a.name: a.labels[j] for a, j in zip(self.axes, self.cell_levels[cell])}

    def chunks(self) -> list[range]:
        """The runs of each table chunk, in order."""
        return [range(a, min(a + self.chunk_runs, self.n_runs)) for a in range(0, self.n_runs, self.chunk_runs)]

    def fingerprint_data(self) -> dict:
        """Everything that decides the table's rows (compared before resuming): the plan, and
        the contents of the user's files it names (``files``, :func:`file_digests`; absent when
        it names none, so a study of the shipped arms keeps its fingerprint)."""
        data = {"format": TABLE_FORMAT, "kind": self.kind, "template": self.template,
                "axes": [[a.name, list(a.labels)] + ([] if a.values is None else [list(a.values)])
                         for a in self.axes],
                "runs": self.runs, "seed": self.seed,
                "chunk_runs": self.chunk_runs, "cells": [to_dict(c) for c in self.cells]}
        files = file_digests(self.cells)
        if files:
            data["files"] = files
        return data

    @classmethod
    def from_data(cls, data: dict, experiment: str, where: str = "study.json") -> "StudyPlan":
        """The plan whose :meth:`fingerprint_data` is ``data`` (read back from a study's manifest;
        threads are this machine's).  Its fingerprint equals the original's, or this refuses."""
        try:
            cells = tuple(case_from_dict({}, c, f"{where}: plan.cells[{i}]") for i, c in enumerate(data["cells"]))
            axes = tuple(Axis(a[0], tuple(a[1]), tuple(a[2]) if len(a) > 2 else None) for a in data["axes"])
            plan = cls(experiment, data["kind"], data["template"], axes, cells, int(data["runs"]), int(data["seed"]),
                       0, int(data["chunk_runs"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: key 'plan' is not a study plan ({type(exc).__name__}: {exc})") from None
        now = plan.fingerprint_data()
        changed = [f for f in sorted(set(now.get("files", {})) | set(data.get("files", {})))
                   if now.get("files", {}).get(f) != data.get("files", {}).get(f)]
        if changed:
            raise ConfigError(f"{where}: the study was made with other contents of {changed[0]}"
                              + (f" (and {len(changed) - 1} more files)" if len(changed) > 1 else "")
                              + "; its runs would mix two versions. Run it again with --fresh, or restore the file")
        if len(plan.cell_levels) != len(cells) or now != data:
            raise ConfigError(f"{where}: key 'plan' does not rebuild the same study (written by another version?)")
        return plan

    def fingerprint(self) -> str:
        """sha256 of :meth:`fingerprint_data` (computed once: a plan is frozen)."""
        return self._fingerprint

    @functools.cached_property
    def _fingerprint(self) -> str:
        return data_fingerprint(self.fingerprint_data())

    def with_controller_params(self, overrides: dict[str, dict], experiment: str) -> "StudyPlan":
        """The same study with ``overrides`` (controller name -> config keys) applied to every cell
        of that controller, under another experiment name (its own runs/ folder)."""
        cells = tuple(dataclasses.replace(c, controller_params=dataclasses.replace(
                          c.controller_params, **overrides[c.controller]))  # type: ignore[type-var]  # (a built Config)
                      if c.controller in overrides else c for c in self.cells)
        return dataclasses.replace(self, cells=cells, experiment=experiment)


def _template(exp_cases, raw_cases, name: str, where: str, table: str):
    names = [c.name for c in exp_cases]
    if not name:
        return exp_cases[0], raw_cases[0]
    if name not in names:
        raise ConfigError(f"{where}: key '{table}.case' = {name!r} is not a case; allowed: "
                          + ", ".join(repr(n) for n in names))
    i = names.index(name)
    return exp_cases[i], raw_cases[i]


def chunk_runs_for(given: int, template: CaseConfig, n_runs: int) -> int:
    """Runs per chunk: given, or about 20 s of work at 8 us a tick (this machine's speed)."""
    if given:
        return min(given, n_runs)
    per_run_s = template.n_steps * 8e-6
    return int(min(n_runs, max(16, min(4096, round(20.0 / max(per_run_s, 1e-9))))))


def montecarlo_plan(name: str, cases, raw_cases, mc: MonteCarloConfig, where: str) -> StudyPlan:
    """The study of a ``[montecarlo]`` table: its template case, ``runs`` seeds."""
    template, _ = _template(cases, raw_cases, mc.case, where, "montecarlo")
    u = template.uncertainty
    if not (u.param_spread or u.disturbance_spread or u.noise_q_rad or u.noise_dq_rad_s):
        raise ConfigError(f"{where}: case {template.name!r} draws nothing: set uncertainty.param_spread, "
                          "disturbance_spread or encoder noise for a Monte Carlo study")
    return StudyPlan(name, "montecarlo", template.name, (), (template,), mc.runs, mc.seed, mc.threads,
                     chunk_runs_for(mc.chunk_runs, template, mc.runs))


def _dotted(key: str, value: Any) -> dict:
    out: dict = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def _label(key: str, value: Any) -> str:
    """A grid value's label: a law in a file as ``file.py:Class`` (its path is in the cells)."""
    if key == "controller" and isinstance(value, str):
        from afismc.config import law_label

        return law_label(value)
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def _metric_names() -> set[str]:
    from afismc.sim import metrics

    return set(metrics.ALL_METRICS)


def check_cells(cells, where: str) -> None:
    """Validate every cell as a run would build it, without building a plant per cell: one cell of
    each kind (plant, reference, timing, uncertainty, belief, law) is assembled whole, and every
    other cell's controller is built on its kind's plant."""
    from afismc.sim.case import assemble, controller_for

    kinds: dict = {}
    for cell in cells:
        kind = dataclasses.replace(cell, name="", seed=0, thesis=None, controller_params=None)
        try:
            if kind not in kinds:
                kinds[kind] = assemble(cell).plant
            else:
                controller_for(cell, kinds[kind])
        except ConfigError as exc:
            label = cell.name[cell.name.find("[") + 1:-1] if cell.name.endswith("]") else ""
            raise ConfigError(f"{where}: sweep cell [{label}]: {exc}") from None


def sweep_plan(name: str, defaults: dict, cases, raw_cases, data: dict, where: str) -> StudyPlan:
    """The study of a ``[sweep]`` table (see the module docstring); every cell validated."""
    data = dict(data)
    grid, axes_raw = data.pop("grid", {}), data.pop("axes", [])
    cfg = build(SweepConfig, data, where=where, prefix="sweep.")
    template, raw = _template(cases, raw_cases, cfg.case, where, "sweep")
    if not isinstance(grid, dict):
        raise ConfigError(f"{where}: key 'sweep.grid' must be a table of dotted keys = [values]")
    if not isinstance(axes_raw, list):
        raise ConfigError(f"{where}: key 'sweep.axes' must be an array of tables ([[sweep.axes]])")
    axes, overrides = [], []
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: key 'sweep.grid.{key}' must be a non-empty list of values")
        labels = tuple(_label(key, v) for v in values)
        if len(set(labels)) < len(labels):           # two laws of one file name and class: their paths
            labels = tuple(_label("", v) for v in values)
        axes.append(Axis(key, labels, tuple(values)))
        overrides.append([_dotted(key, v) for v in values])
    for i, ax in enumerate(axes_raw):
        w = f"sweep.axes[{i}]"
        if not isinstance(ax, dict) or set(ax) - {"name", "levels"} or not isinstance(ax.get("name"), str):
            raise ConfigError(f"{where}: {w} must be a table with a 'name' (a string) and 'levels'; allowed keys: "
                              "levels, name")
        levels = ax.get("levels")
        if not isinstance(levels, list) or not levels or not all(isinstance(v, dict) for v in levels):
            raise ConfigError(f"{where}: {w}.levels must be a non-empty array of tables ([[sweep.axes.levels]])")
        for j, lv in enumerate(levels):
            if not isinstance(lv.get("label"), str) or not lv["label"]:
                raise ConfigError(f"{where}: {w}.levels[{j}] needs a 'label' (a non-empty string)")
        axes.append(Axis(ax["name"], tuple(lv["label"] for lv in levels)))
        overrides.append([{k: v for k, v in lv.items() if k != "label"} for lv in levels])
    names = [a.name for a in axes]
    for a in axes:
        if len(a.labels) > MAX_LEVELS:
            raise ConfigError(f"{where}: sweep axis {a.name!r} has {len(a.labels)} levels; allowed: at most "
                              f"{MAX_LEVELS}")
        if a.name == "seed" or any("seed" in lv for lv in overrides[names.index(a.name)]):
            raise ConfigError(f"{where}: sweep axis {a.name!r} sets 'seed'; a study draws each run's seed from "
                              "sweep.seed and the run's number (set sweep.runs for more seeds)")
        column = a.name.replace(".", "__")
        if column in RESERVED_AXES or column in _metric_names() or not column.replace("__", "_").isidentifier():
            raise ConfigError(f"{where}: sweep axis {a.name!r} would be the table column {column!r}, which is "
                              "taken or not a plain name; allowed: a name of letters, digits, '_' and '.' other than "
                              + ", ".join(RESERVED_AXES) + " and the metric names")
    n_cells = math.prod(len(a.labels) for a in axes)
    if n_cells > MAX_CELLS:
        raise ConfigError(f"{where}: the sweep's axes make {n_cells:.3g} cells ("
                          + " x ".join(str(len(a.labels)) for a in axes) + f"); allowed: at most {MAX_CELLS}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{where}: sweep axis {dup[0]!r} is given twice (as a grid key and an axis, or twice)")
    taken: dict[str, str] = {}
    for a in axes:                            # two axes one column: a table no read could split
        for col in dict.fromkeys((a.column, a.label_column)):
            if col in taken:
                raise ConfigError(f"{where}: sweep axes {taken[col]!r} and {a.name!r} would both be the table column "
                                  f"{col!r}; allowed: axes whose columns differ (rename one)")
            taken[col] = a.name
    for a in axes:
        if len(set(a.labels)) != len(a.labels):
            raise ConfigError(f"{where}: sweep axis {a.name!r} has two levels with the same label")
    cells = []
    for combo in itertools.product(*[range(len(a.labels)) for a in axes]):     # StudyPlan.cell_levels' order
        table = raw
        for a_i, j in enumerate(combo):
            table = merge(table, overrides[a_i][j])
        label = ", ".join(f"{a.name}={a.labels[j]}" for a, j in zip(axes, combo))
        table = dict(table, name=f"{template.name}[{label}]" if label else template.name)
        cells.append(case_from_dict(defaults, table, where=f"{where}: sweep cell [{label}]", check=False))
    check_cells(cells, where)
    return StudyPlan(name, "sweep", template.name, tuple(axes), tuple(cells), cfg.runs, cfg.seed, cfg.threads,
                     chunk_runs_for(cfg.chunk_runs, template, len(cells) * cfg.runs))
