"""Experiment files: their format, and what running one writes.

An experiment file (``experiments/<name>.toml``) is data only::

    description = "..."
    [defaults]                      # merged into every case (tables merge key by key)
    duration_s = 10.0
    [defaults.reference]
    kind = "ramp"
    [defaults.controller_params.ismc]   # per controller; afismc starts from the ismc table,
    gamma_nm = 20.0                     # so ISMC and AFISMC share their base gains
    [[cases]]
    name = "ISM"
    controller = "ismc"

Every key is checked against :class:`afismc.sim.case.CaseConfig` and the controller's config;
unknown keys, wrong types and out-of-range values are errors that name the file and the key.
Optional tables: ``[montecarlo]`` or ``[sweep]`` (the file is a study: :mod:`afismc.studies.sweep`), or
``[readings]`` (a study of the thesis's open choices: :mod:`afismc.studies.readings`), and ``[tuning]``
(:class:`afismc.studies.tuning.TuningConfig`).

:func:`run_experiment` runs every case and writes ``runs/<name>/``: ``summary.json`` (the public
contract, :func:`case_summary`), ``<case>.npz`` (every recorded signal), ``<case>.png``,
``compare.png`` and the logs each case's sinks write (``<case>.mcap``, ``<case>.rrd``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from afismc import interrupts
from afismc import plots as plotting
from afismc.config import build, checked, table_of, to_dict
from afismc.errors import ConfigError
from afismc.files import FolderLock, check_names, safe_name, strict_json
from afismc.logs.mcap_log import McapSink
from afismc.logs.rerun_log import RerunSink
from afismc.shipped import experiment_path
from afismc.sim.case import CaseConfig, case_from_dict, check_record_size, sweep_files_resolved, with_files_resolved
from afismc.sim.metrics import run_status
from afismc.sim.results import RunResult
from afismc.sim.simulate import run_case
from afismc.studies.claims import ClaimsConfig, claims_from_dict
from afismc.studies.readings import ReadingsConfig, readings_from_dict, readings_plan
from afismc.studies.sweep import MonteCarloConfig, StudyPlan, montecarlo_plan, sweep_plan
from afismc.studies.tuning import TuningConfig, tuning_table


@dataclass(frozen=True)
class Experiment:
    """A loaded, fully validated experiment file."""
    name: str                                # the file's stem (its runs/<name>/ folder)
    path: Path
    description: str
    cases: tuple[CaseConfig, ...]
    source_text: str                         # the file as read (attached to every MCAP)
    montecarlo: MonteCarloConfig | None = None
    tuning: TuningConfig | None = None       # a [tuning] table, or None
    study: StudyPlan | None = None           # the study of a [montecarlo] or [sweep] table, validated
    claims: ClaimsConfig | None = None       # a [claims] table, or None
    readings: ReadingsConfig | None = None   # a [readings] table, or None
    raw_defaults: dict | None = None         # the file's [defaults] and [[cases]] tables as read (a study
    raw_cases: tuple = ()                    # re-plans from them, e.g. with other --runs)
    tuning_set: tuple[CaseConfig, ...] = ()  # the cells of [tuning]'s tuning_set sweep, loaded with this file

    def montecarlo_plan(self, mc: MonteCarloConfig) -> StudyPlan:
        """A Monte Carlo of this file's cases with ``mc`` (the command line's overrides applied)."""
        return montecarlo_plan(self.name, self.cases, self.raw_cases, mc, str(self.path))


_TOP_KEYS = {"description", "defaults", "cases", "montecarlo", "sweep", "tuning", "claims", "readings"}


def load_experiment(path: str | Path) -> Experiment:
    """Read and fully validate an experiment file (nothing runs); any bad input is a ConfigError.
    ``path`` is a file's path, or the name of a shipped experiment (``"ramp"``:
    :func:`afismc.shipped.experiment_path`)."""
    path = experiment_path(path)
    where = str(path)
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.toml")) if path.parent.is_dir() else []
        raise ConfigError(f"{where}: no such experiment file; known in {path.parent}: {', '.join(known) or 'none'}")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: not UTF-8 text (byte {exc.start}); allowed: a TOML file in UTF-8") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read it: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: not valid TOML here: arrays or tables nested too deep") from None
    return experiment_from_data(data, path, text)


def experiment_from_data(data: dict, path: Path, text: str = "") -> Experiment:
    """An experiment from a parsed file's tables (``path`` names it in every error)."""
    where = str(path)
    if not path.stem or path.stem.startswith(".") or safe_name(path.stem) != path.stem:
        raise ConfigError(f"{where}: the file's name {path.stem!r} names the output folder runs/<name>; allowed: "
                          "letters, digits, '+', '-', '_' and '.', not starting with '.'")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown key '{unknown[0]}'; allowed keys here: {', '.join(sorted(_TOP_KEYS))}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: key 'description' must be a string")
    defaults = with_files_resolved(table_of(data, "defaults", where) or {}, path.parent, f"{where}: defaults")
    raw_cases = data.get("cases")
    if not isinstance(raw_cases, list) or not raw_cases or not all(isinstance(r, dict) for r in raw_cases):
        raise ConfigError(f"{where}: key 'cases' must be a non-empty array of tables ([[cases]])")
    raw_cases = [with_files_resolved(r, path.parent, f"{where}: cases[{i}]") for i, r in enumerate(raw_cases)]
    check_names([r["name"] if isinstance(r.get("name"), str) else "?" for r in raw_cases], where)
    recorded = not any(k in data for k in ("montecarlo", "sweep", "readings"))   # then they must fit in memory
    cases = []
    for i, raw in enumerate(raw_cases):
        w = f"{where}: cases[{i}]"
        if recorded:               # refused before the case is built (3600 s at 10 kHz sampled GBs first)
            checked(w, check_record_size, checked(w, case_from_dict, defaults, raw, w, False))
        cases.append(checked(w, case_from_dict, defaults, raw, w))
    mc, study = None, None
    if sum(k in data for k in ("montecarlo", "sweep", "readings")) > 1:
        raise ConfigError(f"{where}: a file is a Monte Carlo ([montecarlo]), a sweep ([sweep]) or a map of readings "
                          "([readings]), not two of them")
    if table_of(data, "montecarlo", where) is not None:
        mc = build(MonteCarloConfig, data["montecarlo"], where=where, prefix="montecarlo.")
        study = checked(f"{where}: [montecarlo]", montecarlo_plan, path.stem, cases, raw_cases, mc, where)
    if table_of(data, "sweep", where) is not None:
        sweep = sweep_files_resolved(data["sweep"], path.parent, where)
        study = checked(f"{where}: [sweep]", sweep_plan, path.stem, defaults, cases, raw_cases, sweep, where)
    readings = None
    if table_of(data, "readings", where) is not None:
        readings = readings_from_dict(data["readings"], where)
        study = checked(f"{where}: [readings]", readings_plan, path.stem, readings, path.parent, where,
                        load_experiment)
    claims = None
    if table_of(data, "claims", where) is not None:
        claims = claims_from_dict(data["claims"], study, where)
    tuning, tuning_cells = None, tuple[CaseConfig, ...]()
    if table_of(data, "tuning", where) is not None:
        tuning, tuning_cells = tuning_table(data["tuning"], where, cases, path, load_experiment)
    return Experiment(path.stem, path, description, tuple(cases), text, mc, tuning, study, claims, readings,
                      defaults, tuple(raw_cases), tuning_cells)


def case_summary(result: RunResult, status: str | None = None) -> dict:
    """The summary.json entry of a case (public contract: fields may be added, none renamed).

    ``status`` is ``ok``, ``saturated`` or ``failed`` (:func:`afismc.sim.metrics.run_status`;
    diverged: ``error`` says where) or ``interrupted``."""
    c = result.case
    return {
        "name": c.name,
        "controller": c.controller,
        "belief": c.belief,
        "uncertainty": c.uncertainty.label(),
        "uncertainty_config": to_dict(c.uncertainty),
        "metrics": result.metrics,
        "thesis": c.thesis,
        "files": dict(result.files),
        "ok": result.ok,
        "status": status or run_status(result.ok, (result.metrics or {}).get("saturation_fraction")),
        "error": result.error,
        "steps_completed": len(result.t_s),
        "wall_s": result.wall_s,
        "config": to_dict(c),
    }


def default_sinks(exp: Experiment, case: CaseConfig, out_dir: Path) -> list:
    """The logs of a case: ``<case>.mcap`` (the record) and ``<case>.rrd`` (the look)."""
    stem = safe_name(case.name)
    return [McapSink(out_dir / f"{stem}.mcap", exp.name, exp.path, exp.source_text),
            RerunSink(out_dir / f"{stem}.rrd", exp.name)]


def run_experiment(exp: Experiment, out_root: Path = Path("runs"), *, sinks_for=None,
                   on_case_start=None, progress=None, plots: bool = True,
                   logs: bool = True, drawer: plotting.Drawer | None = None) -> tuple[list[RunResult], dict]:
    """Run every case of ``exp``; write ``<out_root>/<name>/summary.json``, data, plots and logs.

    ``sinks_for(case, out_dir)`` returns the sinks (log writers) of a case (default: an MCAP and a
    Rerun recording per case, see :func:`default_sinks`; none with ``logs=False``);
    ``on_case_start(i, case)`` and ``progress(k, n)`` report progress; ``drawer`` draws the figures
    (:class:`afismc.plots.Drawer`; default: in this process, each as its case ends).  Returns
    (results, summary).

    One run at a time writes into a folder (a lock file; a second refuses).  The folder's old
    summary.json is removed first, and the new one is written when every case has run, so no
    summary vouches for files of another run.  Interrupted (:class:`afismc.interrupts.Interrupted`),
    the summary lists the cases run so far and the one cut off, then the interrupt goes on.
    """
    out = Path(out_root) / exp.name
    results: list[RunResult] = []
    drawer = plotting.Drawer() if drawer is None else drawer
    figures: list[plotting.CaseFigureSink] = []
    with FolderLock(out):
        (out / "summary.json").unlink(missing_ok=True)
        statuses: list[str] = []
        try:
            for i, case in enumerate(exp.cases):
                interrupts.check()
                if on_case_start is not None:
                    on_case_start(i, case)
                sinks = tuple(sinks_for(case, out)) if sinks_for is not None else (
                    tuple(default_sinks(exp, case, out)) if logs else ())
                stem = safe_name(case.name)
                figure = plotting.CaseFigureSink(drawer, out / f"{stem}.png")
                try:
                    res = run_case(case, sinks=((figure,) if plots else ()) + sinks, progress=progress)
                except interrupts.Interrupted as exc:
                    if exc.partial is not None:
                        results.append(exc.partial)
                        statuses.append("interrupted")
                    raise
                res.files["data"] = str(res.write_npz(out / f"{stem}.npz"))
                figures.append(figure)
                results.append(res)
                statuses.append(run_status(res.ok, res.metrics.get("saturation_fraction") if res.metrics else None))
        except interrupts.Interrupted as exc:
            for f in figures:                 # the figures written so far, in their files
                f.drawn(wait=False)
            _write_summary(exp, out, results, statuses, plots=False, interrupted=str(exc))
            raise
        compare = drawer.submit(plotting.compare_figure, [plotting.plot_run(r) for r in results], out / "compare.png",
                                f"{exp.name}: tracking error") if plots and results else None
        for f in figures:
            f.drawn(wait=True)
        summary = _write_summary(exp, out, results, statuses, plots,
                                 None if compare is None else compare.result())
    return results, summary


def _write_summary(exp: Experiment, out: Path, results, statuses, plots: bool, compare: Path | None = None,
                   interrupted: str | None = None) -> dict:
    summary: dict = {"experiment": exp.name, "description": exp.description,
               "status": "interrupted" if interrupted else "complete",
               "cases": [case_summary(r, s) for r, s in zip(results, statuses)]}
    if interrupted:
        summary["interrupted"] = {"reason": interrupted, "cases_not_run": [c.name for c in exp.cases[len(results):]]}
    if plots and compare is not None:
        summary["files"] = {"compare_plot": str(compare)}
    strict_json(out / "summary.json", summary)
    return summary

