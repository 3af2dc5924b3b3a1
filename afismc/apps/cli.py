"""Command line: ``afismc run | montecarlo | tune | bench | report | rrd | view | screenshot | list``.

Each command imports the modules it needs when it runs, so that ``afismc --help`` starts at once
(MuJoCo, numba and Rerun take seconds to load); none of these imports is needed to break a cycle.

Exit codes: 0 done; 1 a case diverged (or every run of a study); 2 bad input (the message names
the file, the key and what is allowed); 3 an output that cannot be written (disk full, file-size
limit, permissions, another run writing into the folder); 130 / 143 interrupted by SIGINT /
SIGTERM (what finished stays valid, the run cut off is marked so).
"""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path

import click
from rich.markup import escape

from afismc import interrupts
from afismc.apps.console import (
    bench_result,
    claims_result,
    console,
    print_error,
    progress_bar,
    readings_result,
    results_table,
    study_result,
    table_of,
    tuning_result,
)
from afismc.errors import ConfigError, OutputError, RecordError
from afismc.shipped import experiments_dir, shipped_experiments


def guarded(fn):
    """Signals handled (:mod:`afismc.interrupts`), and every expected failure turned into a message
    and its exit code instead of a traceback."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with interrupts.handling():
            try:
                return fn(*args, **kwargs)
            except (ConfigError, RecordError) as exc:
                print_error(str(exc))
                sys.exit(2)
            except OutputError as exc:
                print_error(str(exc))
                sys.exit(3)
            except interrupts.Interrupted as exc:
                console.print(f"[yellow]{escape(str(exc))}[/yellow]: {escape(exc.what or 'stopped')}")
                sys.exit(exc.exit_code)
    return wrapper


def return_freed_memory() -> None:
    """glibc's malloc told to map every block of 1 MiB or more on its own (``M_MMAP_THRESHOLD``),
    so that freeing one gives it back.  Why, measured here: loading experiments/realism.toml builds
    2,305 cases to check them, each plant with MuJoCo arenas of ~13 MB; with glibc's moving
    threshold the freed arenas stayed in a fragmented heap, and the process reserved 59 GB
    (1.5 GB resident), so that every later fork (Ray starting its raylet, a subprocess) failed with
    ENOMEM.  With it: 1.5 GB.  Done for the command line's own process (and the tests'), never at
    import.  Elsewhere than glibc: nothing."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").mallopt(-3, 1 << 20)           # -3: M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        pass


@click.group()
def main():
    """afismc: ISMC and AFISMC on MuJoCo arms, reproducing Yitbark (2019)."""
    return_freed_memory()
    _log_to_stderr()


def _log_to_stderr() -> None:
    """The package's own progress notes (the ``afismc`` logger at INFO: a long path's inverse
    kinematics) as plain lines on stderr, once per process; nothing else's logging is touched."""
    import logging

    log = logging.getLogger("afismc")
    if not any(getattr(h, "afismc_cli", False) for h in log.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler.afismc_cli = True                # type: ignore[attr-defined]
        log.addHandler(handler)
        log.setLevel(logging.INFO)


@main.command()
@click.argument("experiment_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out_root", default="runs", show_default=True, type=click.Path(path_type=Path),
              help="where runs/<name>/ is written")
@click.option("--no-plots", is_flag=True, help="skip the PNG plots")
@click.option("--no-logs", is_flag=True, help="skip the MCAP and Rerun files")
@click.option("--fresh", is_flag=True, help="a study: start over instead of resuming its table")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="a study: run its chunks here, or as Ray tasks")
@click.option("--address", default=None, help="with --engine ray: a running cluster (default: start a local one)")
@guarded
def run(experiment_file: Path, out_root: Path, no_plots: bool, no_logs: bool, fresh: bool, engine: str,
        address: str | None):
    """Run every case of EXPERIMENT_FILE (a path, or a shipped name: ramp) and print the results table
    (a study: run it)."""
    from afismc.plots import Drawer

    # the figures are drawn by a process of their own while this one simulates (given a spare core),
    # forked first: before this process starts any thread, and so that it imports matplotlib while
    # this one imports the simulator and loads the file
    spare = len(os.sched_getaffinity(0)) > 1 if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1) > 1
    with Drawer(1 if spare and not no_plots else 0) as drawer:
        from afismc.experiment import load_experiment, run_experiment

        exp = load_experiment(experiment_file)
        if exp.study is not None:             # a Monte Carlo or a sweep: the file's cases are its templates
            drawer.stop()
            _study(exp, exp.study, out_root, fresh, _runner(engine, address))
            if exp.claims is not None:
                from afismc.studies.claims import analyse

                res = analyse(exp.study, exp.claims, Path(out_root) / exp.name)
                claims_result(exp.claims, res, Path(out_root) / exp.name)
            if exp.readings is not None:
                from afismc.studies.readings import analyse as analyse_readings

                res = analyse_readings(exp.study, exp.readings, Path(out_root) / exp.name)
                readings_result(res, Path(out_root) / exp.name)
            return
        with progress_bar("ticks") as update:
            def start(i, case):
                update(0, case.n_steps, f"[{i + 1}/{len(exp.cases)}] {case.name}")

            def progress(k, n):
                update(k, n)

            try:
                results, summary = run_experiment(exp, out_root, on_case_start=start, progress=progress,
                                                  plots=not no_plots, logs=not no_logs, drawer=drawer)
            except interrupts.Interrupted as exc:
                exc.what = (f"the case in progress is marked interrupted (its MCAP failed, with the steps it "
                            f"completed); {Path(out_root) / exp.name / 'summary.json'} lists what ran")
                raise
    console.print(results_table(f"{exp.name}: {exp.description}", summary))
    out = Path(out_root) / exp.name
    what = "data" + ("" if no_plots else "/plots") + ("" if no_logs else "/.mcap/.rrd")
    console.print(escape(f"wrote {out / 'summary.json'} and per-case {what} in {out}/"))
    if not no_logs:
        console.print(escape(f"look at it: afismc view {out}"))
    failed = [r for r in results if not r.ok]
    for r in failed:
        console.print(f"[red]case {escape(r.case.name)} failed:[/red] {escape(r.error or '')}")
    sys.exit(1 if failed else 0)


def _runner(engine: str, address: str | None):
    if engine == "local":
        if address:
            console.print("[red]error:[/red] --address needs --engine ray")
            sys.exit(2)
        return None
    try:
        import ray  # noqa: F401  (only to tell a missing extra from any other failure)
    except ImportError:
        raise ConfigError("--engine ray needs Ray, an optional extra of afismc: pip install 'afismc[ray]' "
                          "(or pip install ray); allowed without it: --engine local") from None
    from afismc.studies.ray_engine import RayRunner

    return RayRunner(address)


def _study(exp, plan, out_root: Path, fresh: bool = False, runner=None) -> dict:
    from afismc.studies.study import run_study

    with progress_bar("runs", plan.n_runs, f"{exp.name}: {plan.n_runs} runs") as update:
        try:
            summary = run_study(plan, out_root, fresh=fresh, description=exp.description, runner=runner,
                                progress=lambda k, n: update(k * plan.n_runs / max(n, 1)))
        except interrupts.Interrupted as exc:
            exc.what = ("the study's finished chunks are kept in its table; run the same command again to resume "
                        "(no summary.json was written)")
            raise
    study_result(exp.name, summary)
    if summary["study"]["failed"] == summary["study"]["runs"]:
        sys.exit(1)
    return summary


@main.command()
@click.argument("experiment_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--runs", type=int, default=None, help="number of runs (default: the file's, else 1000)")
@click.option("--seed", type=int, default=None, help="study seed (default: the file's, else 0)")
@click.option("--case", "case_name", default=None, help="template case (default: the file's, else the first)")
@click.option("--threads", type=int, default=None, help="threads (default: every core)")
@click.option("--out", "out_root", default="runs", show_default=True, type=click.Path(path_type=Path))
@click.option("--fresh", is_flag=True, help="start over instead of resuming the study's table")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="run the chunks here, or as Ray tasks")
@click.option("--address", default=None, help="with --engine ray: a running cluster (default: start a local one)")
@guarded
def montecarlo(experiment_file: Path, runs, seed, case_name, threads, out_root: Path, fresh: bool, engine: str,
               address: str | None):
    """Monte Carlo over the uncertainty of one case of EXPERIMENT_FILE (its draws, per run)."""
    from afismc.config import build, to_dict
    from afismc.experiment import load_experiment
    from afismc.studies.sweep import MonteCarloConfig

    exp = load_experiment(experiment_file)
    mc = exp.montecarlo or MonteCarloConfig()
    over = {k: v for k, v in (("runs", runs), ("seed", seed), ("case", case_name), ("threads", threads))
            if v is not None}
    mc = build(MonteCarloConfig, to_dict(mc) | over, where="command line", prefix="--")
    _study(exp, exp.montecarlo_plan(mc), out_root, fresh, _runner(engine, address))


@main.command()
@click.argument("experiment_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--budget", type=int, default=None, help="runs per case (default: the file's [tuning] budget)")
@click.option("--out", "out_root", default="runs", show_default=True, type=click.Path(path_type=Path))
@guarded
def tune(experiment_file: Path, budget, out_root: Path):
    """Tune the cases named in EXPERIMENT_FILE's [tuning] table (Optuna TPE, same budget each; resumes)."""
    import dataclasses

    from afismc.config import build, to_dict
    from afismc.experiment import load_experiment
    from afismc.studies.tuning import TuningConfig, toml_snippet, tune_experiment

    exp = load_experiment(experiment_file)
    if exp.tuning is None:
        raise ConfigError(f"{experiment_file}: no [tuning] table (cases, budget, seed, duration_s, reference)")
    cfg = exp.tuning
    if budget is not None:          # checked like the file's key: range and type
        build(TuningConfig, {k: v for k, v in to_dict(cfg).items() if k != "reference"} | {"budget": budget},
              where="command line", prefix="--")
        cfg = dataclasses.replace(cfg, budget=budget)
    with progress_bar("trials", cfg.budget * len(cfg.cases), f"{exp.name}: tuning") as update:
        done = [0]

        def progress(name, i, n, best):
            done[0] += 1
            update(done[0], description=f"{name}: {i}/{n}, best {best:.4g}")

        out = tune_experiment(exp, cfg, out_root, progress)
    tuning_result(exp.name, cfg, out, toml_snippet)
    console.print(escape(f"wrote {out['file']}"))


@main.command()
@click.option("--out", "out_dir", default="bench", show_default=True, type=click.Path(path_type=Path))
@click.option("--runs", type=int, default=1000, show_default=True, help="Monte Carlo runs")
@click.option("--quick", is_flag=True, help="small sizes, to check the benchmark itself (not a measurement)")
@click.option("--against", default=None, metavar="COMMIT",
              help="also measure COMMIT's step and Monte Carlo beside this tree's, alternately")
@guarded
def bench(out_dir: Path, runs: int, quick: bool, against: str | None):
    """Measure fuzzy inference, the control step and a Monte Carlo; write bench/results.{json,md}."""
    from afismc.apps.bench import run_bench

    results = run_bench(out_dir, mc_runs=runs, quick=quick, log=console.print, against=against)
    bench_result(results)
    console.print(f"wrote {out_dir / 'results.json'} and {out_dir / 'results.md'}")


@main.command()
@click.option("--out", "out_dir", default="reports", show_default=True, type=click.Path(path_type=Path))
@click.option("--check", is_flag=True, help="run nothing: exit 1 if the report's inputs (sources, models, "
              "experiments) changed since it was written")
@guarded
def report(out_dir: Path, check: bool):
    """Run the thesis's experiments and write reports/thesis.md with plots."""
    from afismc.apps.report import check_report, write_report

    if check:
        changed = check_report(out_dir)
        if changed:
            console.print(escape(f"{out_dir / 'thesis.md'} was written from other inputs; run make report. "
                                 f"{len(changed)} changed: " + ", ".join(changed[:12])
                                 + (" ..." if len(changed) > 12 else "")))
            sys.exit(1)
        console.print(escape(f"{out_dir / 'thesis.md'} is up to date with its inputs"))
        return
    with progress_bar(None, 1, "report") as update:
        path = write_report(out_dir=out_dir, progress=lambda n: update(0, description=f"report: running {n}"))
    console.print(escape(f"wrote {path}"))


@main.command()
@click.argument("mcap_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--out", "out_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="the .rrd to write (default: next to the MCAP)")
@guarded
def rrd(mcap_file: Path, out_file: Path | None):
    """Rebuild a case's Rerun recording from its MCAP alone."""
    from afismc.logs.rerun_log import rrd_from_mcap

    path, what = rrd_from_mcap(mcap_file, out_file)
    console.print(escape(f"wrote {path} from {what}"))


@main.command()
@click.argument("mcap_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--out", "out_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="the bag to write (default: <case>.ros2.mcap next to the MCAP)")
@guarded
def ros2(mcap_file: Path, out_file: Path | None):
    """Write a case's MCAP as a ROS 2 bag (MCAP, CDR: sensor_msgs/msg/JointState on /joint_states and
    /reference/joint_states, the commanded torque on /control/tau_cmd), which ros2 bag reads."""
    from afismc.logs.ros2_bag import ros2_from_mcap

    path, what = ros2_from_mcap(mcap_file, out_file)
    console.print(escape(f"wrote {path} from {what}"))


@main.command()
@click.argument("run", type=click.Path(exists=True, path_type=Path))
@click.option("--cases", default=None, metavar="A,B",
              help="a run folder: the cases to show together (default every one); a study: its run numbers "
                   "(default 0,1,2,3)")
@click.option("--web", is_flag=True, help="serve Rerun's web viewer on 127.0.0.1 instead of opening a window")
@click.option("--port", type=click.IntRange(1, 65535), default=None,
              help="with --web: the page's port (default 9090 when free, else any free one)")
@click.option("--print-only", is_flag=True,
              help="prepare the recording and print the viewer command instead of running it")
@guarded
def view(run: Path, cases: str | None, web: bool, port: int | None, print_only: bool):
    """Show RUN (a runs/<name> folder, a study's folder, an .rrd or an .mcap) in Rerun's viewer:
    a window where there is a display, else (or with --web) the web viewer on 127.0.0.1 until Ctrl-C."""
    import shlex
    import tempfile

    from afismc.apps import viewer
    from afismc.logs.screenshot import rerun_executable

    work = Path(tempfile.mkdtemp(prefix="afismc-view-"))
    keep = False          # only a recording built here for the printed command outlives the command
    try:
        rrd, what = viewer.prepare(run, [c.strip() for c in cases.split(",")] if cases else None, work)
        console.print(escape(f"showing {what}"))
        if print_only:
            keep = work.resolve() in Path(rrd).resolve().parents
            click.echo(shlex.join([rerun_executable(), str(rrd)]))
            return
        if not web and viewer.has_display():
            sys.exit(viewer.native(rrd))
        if not web:
            console.print("no display here (DISPLAY and WAYLAND_DISPLAY unset): serving the web viewer instead")
        server = viewer.serve_web(rrd, port or viewer.WEB_PORT, log=work / "viewer.log")
        try:
            click.echo(f"open {server.url}")
            click.echo("from another machine, forward both ports over SSH, then open the same URL there:")
            click.echo(f"  {viewer.tunnel_hint(server)}")
            click.echo("Ctrl-C stops the viewer")
            while server.process.poll() is None:
                interrupts.check()
                time.sleep(0.2)
            interrupts.check()
            raise RecordError(f"{rrd}: Rerun's web viewer exited by itself (status {server.process.returncode})")
        except interrupts.Interrupted as exc:
            console.print("viewer stopped")
            if exc.signal_name != "SIGINT":     # Ctrl-C is how a user stops it (exit 0); SIGTERM is 143
                raise
        finally:
            server.stop()
    finally:
        if not keep:
            viewer.remove(work)


@main.command()
@click.argument("rrd_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("png_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--time", "time_s", type=float, default=None, help="time cursor, s (default: the end)")
@guarded
def screenshot(rrd_file: Path, png_file: Path, time_s: float | None):
    """Render RRD_FILE in a headless Rerun viewer and save PNG_FILE (needs a Vulkan driver)."""
    from afismc.logs.screenshot import screenshot as shoot

    console.print(escape(f"wrote {shoot(rrd_file, png_file, time_s)}"))


def _config_classes() -> dict[str, type]:
    """The config tables a user can look up: every controller, and the case's parts."""
    from afismc.controllers import REGISTRY
    from afismc.sim.case import CaseConfig
    from afismc.sim.references import REFERENCE_KINDS
    from afismc.studies.readings import ReadingsConfig
    from afismc.studies.study import MonteCarloConfig
    from afismc.studies.tuning import TuningConfig

    return ({name: cls.Config for name, cls in sorted(REGISTRY.items())}
            | {"case": CaseConfig, "montecarlo": MonteCarloConfig, "tuning": TuningConfig, "readings": ReadingsConfig}
            | {f"reference.{k}": v for k, v in REFERENCE_KINDS.items()})


@main.command("list")
@click.option("--params", "params", default=None, metavar="NAME",
              help="the keys of a config table: a controller (its controller_params), case, montecarlo, "
                   "tuning, readings or reference.<kind>")
@click.option("--readings", "show_readings", is_flag=True,
              help="what the thesis leaves open: every reading axis, its levels and the passage allowing each")
def list_cmd(params: str | None, show_readings: bool):
    """List the shipped experiments and registered controllers, one config table's keys, or the readings."""
    from afismc.config import describe
    from afismc.controllers import REGISTRY

    if show_readings:
        from afismc.studies.readings import RULE, axes_table

        table = table_of("What the thesis leaves open (first level of each axis: the baseline; (default): what "
                         "afismc does unless told; * no printed passage supports it)")
        for col in ("axis", "scope", "level", "meaning", "passage"):
            table.add_column(col, overflow="fold")
        last = None
        for row in axes_table():
            first = row["axis"] != last
            last = row["axis"]
            table.add_row(escape(row["axis"] if first else ""), row["scope"] if first else "",
                          escape(row["level"] + (" *" if row["departs"] else "") + (" (default)" if row["default"]
                                                                                     else "")), escape(row["meaning"]),
                          escape(row["passage"]))
        console.print(table)
        console.print(escape("The rule that picks the default reading: " + RULE))
        return

    if params is not None:
        classes = _config_classes()
        if params not in classes:
            console.print(f"[red]error:[/red] --params {params!r} is not a config table; allowed: "
                          + ", ".join(classes))
            sys.exit(2)
        cls = classes[params]
        table = table_of(escape(f"{params}: {(cls.__doc__ or '').strip().splitlines()[0]}"))
        for col in ("key", "type", "default", "range", "doc"):
            table.add_column(col, overflow="fold")
        for row in describe(cls):
            table.add_row(*(escape(str(row[k])) for k in ("key", "type", "default", "range", "doc")))
        console.print(table)
        return
    console.print(f"experiments shipped ({experiments_dir()}; run one by its name or any file by its path):")
    for p in shipped_experiments():
        console.print(f"  {p.stem}")
    console.print("controllers: " + ", ".join(sorted(REGISTRY)))
    from afismc.controllers.user import entry_point_names
    installed = entry_point_names()
    console.print("controllers installed by packages (entry points, group afismc.controllers): "
                  + (", ".join(installed) if installed else "none"))
    console.print("config keys of any of them: afismc list --params NAME")


if __name__ == "__main__":
    main()
