"""Command line: ``afismc run | montecarlo | tune | bench | report | rrd | view | screenshot | list``.

Each command imports the modules it needs when it runs, so that ``afismc --help`` starts at once
(MuJoCo, numba and Rerun take seconds to load); none of these imports is needed to break a cycle.

Exit codes: 0 done; 1 a case diverged (or every run of a study); 2 bad input (the message names
the file, the key and what is allowed); 3 an output that cannot be written (disk full, file-size
limit, permissions, another run writing into the folder); 130 / 143 interrupted by SIGINT /
SIGTERM (what finished stays valid, the run cut off is marked so).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import time
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape

from afismc import interrupts
from afismc.errors import ConfigError, OutputError, RecordError

console = Console(width=None if sys.stdout.isatty() else 170)

#: seconds between two plain progress lines when stdout is not a terminal
PLAIN_EVERY_S = float(os.environ.get("AFISMC_PROGRESS_EVERY_S", "5"))


@contextlib.contextmanager
def progress_bar(unit: str | None, total: float = 1, description: str = ""):
    """The one progress display of every long command; yields ``update(done, total=None,
    description=None)``.  On a terminal: rich's bar.  Elsewhere (a CI log, nohup, a notebook's
    ``!afismc``): a plain line to stderr every :data:`PLAIN_EVERY_S` seconds and at the end, with
    done / total, the rate and the time left (``unit`` None: the stage and the time since the start),
    so that no long command is silent."""
    if console.is_terminal:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                      TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=True) as bar:
            task = bar.add_task(escape(description), total=total)

            def update(done, total=None, description=None):
                bar.update(task, completed=done, **({} if total is None else {"total": total}),
                           **({} if description is None else {"description": escape(description)}))
            yield update
        return
    st = {"t0": time.monotonic(), "last": -math.inf, "total": total, "what": description}

    def update(done, total=None, description=None):
        st["total"] = st["total"] if total is None else total
        st["what"] = st["what"] if description is None else description
        now = time.monotonic()
        if now - st["last"] < PLAIN_EVERY_S and done < st["total"]:
            return
        st["last"] = now
        if unit is None:                       # stages without a count: what runs, and since when
            click.echo(f"{st['what']} ({now - st['t0']:.0f} s)", err=True)
            return
        rate = done / max(now - st["t0"], 1e-9)
        left = f"{(st['total'] - done) / rate:.0f} s left" if rate > 0 else "time left unknown"
        click.echo(f"{st['what']}: {done:.0f}/{st['total']:.0f} {unit} ({100 * done / max(st['total'], 1e-300):.0f} %),"
                   f" {rate:.3g} {unit}/s, {left}", err=True)
    yield update


def _table(title: str):
    """A rich table (imported when one is printed: ``afismc --help`` needs none)."""
    from rich.table import Table

    return Table(title=title)


def _fmt(x, digits=4):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def results_table(title: str, summary: dict):
    table = _table(escape(title))
    for col in ("case", "controller", "belief", "uncertainty", "RMS (rad)", "thesis RMS", "ratio",
                "max |e| (rad)", "ITAE", "sat. frac", "status"):
        table.add_column(col, justify="right" if col[0].isupper() or col in ("ratio",) else "left")
    for c in summary["cases"]:
        m = c["metrics"]
        th = (c["thesis"] or {}).get("rms_rad")
        rms = m.get("rms_rad")
        ratio = f"{rms / th:.3g}" if th and rms is not None else "-"
        table.add_row(escape(c["name"]), c["controller"], c["belief"], c["uncertainty"], _fmt(rms), _fmt(th), ratio,
                      _fmt(m.get("max_abs_error_rad")), _fmt(m.get("itae_rad_s2")),
                      _fmt(m.get("saturation_fraction"), 3), "ok" if c["ok"] else "FAILED")
    return table


def guarded(fn):
    """Signals handled (:mod:`afismc.interrupts`), and every expected failure turned into a message
    and its exit code instead of a traceback."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with interrupts.handling():
            try:
                return fn(*args, **kwargs)
            except (ConfigError, RecordError) as exc:
                console.print(f"[red]error:[/red] {escape(str(exc))}")
                sys.exit(2)
            except OutputError as exc:
                console.print(f"[red]error:[/red] {escape(str(exc))}")
                sys.exit(3)
            except interrupts.Interrupted as exc:
                console.print(f"[yellow]{escape(str(exc))}[/yellow]: {escape(getattr(exc, 'what', 'stopped'))}")
                sys.exit(exc.exit_code)
    return wrapper


@click.group()
def main():
    """afismc: ISMC and AFISMC on MuJoCo arms, reproducing Yitbark (2019)."""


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
    """Run every case of EXPERIMENT_FILE and print the results table (a study: run it)."""
    from afismc.experiment import load_experiment, run_experiment

    exp = load_experiment(experiment_file)
    if exp.study is not None:             # a Monte Carlo or a sweep: the file's cases are its templates
        _study(exp, exp.study, out_root, fresh, _runner(engine, address))
        if exp.claims is not None:
            from afismc.studies.claims import analyse

            res = analyse(exp.study, exp.claims, Path(out_root) / exp.name)
            c = res["counts"]
            console.print(f"claims: {exp.claims.subject} RMS <= {exp.claims.baseline} in {c['wins']} of {c['fair']} "
                          f"fair cells, chattering within {exp.claims.max_chattering_ratio:g}x in {c['calm']}; "
                          f"wrote claims.json, claims.md, claims.png in {Path(out_root) / exp.name}")
        if exp.readings is not None:
            from afismc.studies.readings import analyse as analyse_readings

            res = analyse_readings(exp.study, exp.readings, Path(out_root) / exp.name)
            ch = res["choice"]
            console.print(escape(f"readings: {len(res['readings'])} readings; the rule kept {ch['kept']} of "
                                 f"{ch['candidates']} candidates and chose {ch['reading']!r}"
                                 + (f" ({ch['design']['wins']} of {ch['design']['fair']} design-set wins)"
                                    if ch["reading"] else "")
                                 + f"; wrote readings.json, readings.md, readings.png in {Path(out_root) / exp.name}"))
        return
    with progress_bar("ticks") as update:
        def start(i, case):
            update(0, case.n_steps, f"[{i + 1}/{len(exp.cases)}] {case.name}")

        def progress(k, n):
            update(k, n)

        try:
            results, summary = run_experiment(exp, out_root, on_case_start=start, progress=progress,
                                              plots=not no_plots, logs=not no_logs)
        except interrupts.Interrupted as exc:
            exc.what = (f"the case in progress is marked interrupted (its MCAP failed, with the steps it completed); "
                        f"{Path(out_root) / exp.name / 'summary.json'} lists what ran")
            raise
    console.print(results_table(f"{exp.name}: {exp.description}", summary))
    out = Path(out_root) / exp.name
    what = "data/plots" + ("" if no_logs else "/.mcap/.rrd")
    console.print(escape(f"wrote {out / 'summary.json'} and per-case {what} in {out}/"))
    if not no_logs:
        console.print(escape(f"look at it: afismc view {out}"))
    failed = [r for r in results if not r.ok]
    for r in failed:
        console.print(f"[red]case {escape(r.case.name)} failed:[/red] {escape(r.error)}")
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
    st = summary["study"]
    table = _table(f"{exp.name}: {st['runs']} runs of {st['template_case']} in {st['cells']} cell(s), "
                        f"seed {st['seed']} ({st['failed']} diverged)")
    table.add_column("cell", justify="left")
    table.add_column("metric", justify="left")
    for col in ("p5", "p50", "p95", "max"):
        table.add_column(col, justify="right")
    for cell in summary["cells"][:40]:
        label = escape(", ".join(f"{k}={v}" for k, v in cell["levels"].items()) or cell["name"])   # user text
        if all(cell["percentiles"][k] is None for k in ("rms_rad", "max_abs_error_rad", "chattering_nm_per_s")):
            table.add_row(label, f"every one of its {cell['runs']} runs diverged", "-", "-", "-", "-")
            continue
        for key in ("rms_rad", "max_abs_error_rad", "chattering_nm_per_s"):
            p = cell["percentiles"][key]
            if p is not None:
                table.add_row(label, key, *(_fmt(p[c]) for c in ("p5", "p50", "p95", "max")))
                label = ""
    console.print(table)
    if len(summary["cells"]) > 40:
        console.print(f"... and {len(summary['cells']) - 40} more cells (in {summary['files']['summary']})")
    console.print(f"{st['runs']} runs ({st['chunks_run']} of {st['chunks']} chunks run here, {st['chunks_resumed']} "
                  f"resumed) in {st['wall_seconds']:.1f} s wall ({st['env_steps_per_s']:.3g} steps/s, peak memory "
                  f"{st['peak_rss_mb']:.0f} MB)")
    console.print(escape("wrote " + ", ".join(summary["files"].values())))
    if st["failed"]:
        console.print(f"[yellow]{st['failed']} of {st['runs']} runs diverged[/yellow] (ok = false in the table, with "
                      "the time and the reason)")
    if st["failed"] == st["runs"]:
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
    table = _table(f"{exp.name}: {cfg.sampler} search, {cfg.budget} runs each, seed {cfg.seed}, "
                        f"{cfg.objective} on the tuning reference")
    for col in ("case", "start", "best", "best run"):
        table.add_column(col)
    for r in out["results"]:
        table.add_row(r["case"], _fmt(r["start_value"]), _fmt(r["best_value"]), str(r["best_index"]))
    console.print(table)
    for r in out["results"]:
        console.print(escape(f"# {r['case']} ({r['controller']})\n{toml_snippet(r)}"))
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
    f, s, m = results["fis"], results["step"], results["montecarlo"]
    console.print(f"fis: {f['speedup']:.0f}x scikit-fuzzy ({f['ours_us']:.2f} us vs {f['skfuzzy_us']:.0f} us), "
                  f"max diff {f['max_abs_diff']:.2g}")
    console.print(f"step: {s['closed_loop_us']:.1f} us closed loop = {s['ratio_to_mj_step']:.2f} x mj_step "
                  f"({s['mj_step_us']:.2f} us); with logging {s['with_logging_us']:.1f} us")
    console.print(f"montecarlo: {m['runs']} x {m['sim_seconds_each']:g} s in {m['wall_seconds']:.1f} s, "
                  f"peak {m['peak_rss_mb']:.0f} MB")
    console.print(f"wrote {out_dir / 'results.json'} and {out_dir / 'results.md'}")


@main.command()
@click.option("--out", "out_dir", default="reports", show_default=True, type=click.Path(path_type=Path))
@guarded
def report(out_dir: Path):
    """Run the thesis's experiments and write reports/thesis.md with plots."""
    from afismc.apps.report import write_report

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
    import time

    from afismc.apps import viewer
    from afismc.logs.screenshot import rerun_executable

    work = Path(tempfile.mkdtemp(prefix="afismc-view-"))
    keep = print_only
    try:
        rrd, what = viewer.prepare(run, [c.strip() for c in cases.split(",")] if cases else None, work)
        console.print(escape(f"showing {what}"))
        if print_only:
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

        table = _table("What the thesis leaves open (first level of each axis: the baseline; (default): what "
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
        table = _table(escape(f"{params}: {(cls.__doc__ or '').strip().splitlines()[0]}"))
        for col in ("key", "type", "default", "range", "doc"):
            table.add_column(col, overflow="fold")
        for row in describe(cls):
            table.add_row(*(escape(str(row[k])) for k in ("key", "type", "default", "range", "doc")))
        console.print(table)
        return
    for p in sorted(Path("experiments").glob("*.toml")):
        console.print(p.stem)
    console.print("controllers: " + ", ".join(sorted(REGISTRY)))
    console.print("config keys of any of them: afismc list --params NAME")


if __name__ == "__main__":
    main()
