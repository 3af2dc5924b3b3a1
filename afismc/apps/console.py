"""What the command line prints: the console, the one progress display, and the tables and lines
each command shows of what it did (the commands themselves are :mod:`afismc.apps.cli`).

rich is imported where a bar or a table is drawn, so that ``afismc --help`` starts at once.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape

from afismc.errors import ConfigError

#: no emoji codes: a law, case or file named like one (``laws.py:Boom:``) is printed as written
console = Console(width=None if sys.stdout.isatty() else 170, emoji=False)


def print_error(text: str, style: str = "red", label: str = "error") -> None:
    """``error: <text>`` on one line however long (a message is never wrapped: it is grepped)."""
    console.print(f"[{style}]{label}:[/{style}] {escape(text)}", soft_wrap=True)

#: seconds between two plain progress lines when stdout is not a terminal (AFISMC_PROGRESS_EVERY_S)
PLAIN_EVERY_S = 5.0


def plain_every_s() -> float:
    """``AFISMC_PROGRESS_EVERY_S`` (s, 0 or more, finite), read when a progress display starts, so a
    bad value fails the command that shows progress, naming the variable, and never ``--help``."""
    raw = os.environ.get("AFISMC_PROGRESS_EVERY_S")
    if raw is None:
        return PLAIN_EVERY_S
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"environment variable AFISMC_PROGRESS_EVERY_S = {raw!r}; allowed: a number of seconds "
                          "between progress lines, 0 or more (0: every update)")
    return value


#: the plain progress line's rate is measured over this last stretch of time, s (not since the
#: command started: a run of many cases read slower with each case)
RATE_WINDOW_S = 10.0


@contextlib.contextmanager
def progress_bar(unit: str | None, total: float = 1, description: str = ""):
    """The one progress display of every long command; yields ``update(done, total=None,
    description=None)``.  On a terminal: rich's bar.  Elsewhere (a CI log, nohup, a notebook's
    ``!afismc``): a plain line to stderr every :func:`plain_every_s` seconds and at the end, with
    done / total, the rate over the last :data:`RATE_WINDOW_S` of the current stage (a new
    description or a count that starts again begins a new one) and the time left (``unit`` None:
    the stage and the time since the start),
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
    every_s = plain_every_s()
    t0 = time.monotonic()
    st = {"t0": t0, "last": -math.inf, "total": total, "what": description}
    recent: list[tuple[float, float]] = [(t0, 0.0)]   # (time s, done) over the last RATE_WINDOW_S

    def update_lines(done, total=None, description=None):   # (the display without a terminal)
        st["total"] = st["total"] if total is None else total
        now = time.monotonic()
        if (description is not None and description != st["what"]) or done < recent[-1][1]:
            recent[:] = [(now, 0.0 if done < recent[-1][1] else recent[-1][1])]   # a new case: its own rate
        st["what"] = st["what"] if description is None else description
        recent.append((now, float(done)))
        while len(recent) > 2 and now - recent[1][0] > RATE_WINDOW_S:
            del recent[0]
        if now - st["last"] < every_s and done < st["total"]:
            return
        st["last"] = now
        if unit is None:                       # stages without a count: what runs, and since when
            click.echo(f"{st['what']} ({now - st['t0']:.0f} s)", err=True)
            return
        (t_a, done_a), (t_b, done_b) = recent[0], recent[-1]
        rate = (done_b - done_a) / max(t_b - t_a, 1e-9)
        left = f"{(st['total'] - done) / rate:.0f} s left" if rate > 0 else "time left unknown"
        click.echo(f"{st['what']}: {done:.0f}/{st['total']:.0f} {unit} ({100 * done / max(st['total'], 1e-300):.0f} %),"
                   f" {rate:.3g} {unit}/s, {left}", err=True)
    yield update_lines


def table_of(title: str):
    """A rich table (imported when one is printed: ``afismc --help`` needs none)."""
    from rich.table import Table

    return Table(title=title)


def fmt(x, digits=4):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def results_table(title: str, summary: dict):
    from afismc.config import law_label

    table = table_of(escape(title))
    # the tool point's RMS error where an arm has a tool site (the Cartesian metric of summary.json)
    tool = any(math.isfinite((c["metrics"] or {}).get("cartesian_rms_m") or math.nan) for c in summary["cases"])
    for col in ("case", "controller", "belief", "uncertainty", "RMS (rad)", "thesis RMS", "ratio",
                "max |e| (rad)", "ITAE", *(("tool RMS (m)",) if tool else ()), "sat. frac", "status"):
        table.add_column(col, justify="right" if col[0].isupper() or col in ("ratio", "tool RMS (m)") else "left")
    for c in summary["cases"]:
        m = c["metrics"]
        th = (c["thesis"] or {}).get("rms_rad")
        rms = m.get("rms_rad")
        ratio = f"{rms / th:.3g}" if th and rms is not None else "-"
        table.add_row(escape(c["name"]), escape(law_label(c["controller"])), c["belief"], c["uncertainty"], fmt(rms),
                      fmt(th), ratio, fmt(m.get("max_abs_error_rad")), fmt(m.get("itae_rad_s2")),
                      *((fmt(m.get("cartesian_rms_m")),) if tool else ()),
                      fmt(m.get("saturation_fraction"), 3),
                      {"ok": "ok", "failed": "FAILED", "saturated": "SATURATED"}.get(c["status"], c["status"]))
    return table


def study_result(name: str, summary: dict) -> None:
    """A study's percentiles per cell (the first 40), its timing and what it wrote."""
    st = summary["study"]
    table = table_of(f"{name}: {st['runs']} runs of {st['template_case']} in {st['cells']} cell(s), "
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
                table.add_row(label, key, *(fmt(p[c]) for c in ("p5", "p50", "p95", "max")))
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
    if st.get("saturated"):
        console.print(f"[yellow]{st['saturated']} of {st['runs']} runs saturated[/yellow] (a motor at its limit more "
                      "than 5 % of the time: saturation_fraction in the table; per cell in summary.json)")


def claims_result(claims, res: dict, out: Path) -> None:
    """The claims matrix's verdicts, one line each (wins / ties / losses, the ratio and its interval),
    and its calm count."""
    from afismc.studies.verdict import short

    c = res["counts"]
    for name, v in c["verdict"].items():
        console.print(escape(f"claims: {name}: wins / ties / losses, geo-mean RMS ratio [95 % interval]: "
                             f"{short(v)}"))
    console.print(f"claims: {claims.subject} chattering within {claims.max_chattering_ratio:g}x "
                  f"{claims.baseline}'s in {c['calm']} of {c['fair']} fair cells; "
                  f"wrote claims.json, claims.md, claims.png in {out}")


def readings_result(res: dict, out: Path) -> None:
    """One line: how many readings, and which one the rule chose."""
    ch = res["choice"]
    console.print(escape(f"readings: {len(res['readings'])} readings; the rule kept {ch['kept']} of "
                         f"{ch['candidates']} candidates and chose {ch['reading']!r}"
                         + (f" ({ch['design']['wins']} of {ch['design']['fair']} design-set wins)"
                            if ch["reading"] else "")
                         + f"; wrote readings.json, readings.md, readings.png in {out}"))


def tuning_result(name: str, cfg, out: dict, snippet) -> None:
    """The start and best value of every tuned case, and each one's TOML snippet (``snippet(result)``)."""
    from afismc.config import law_label

    table = table_of(f"{name}: {cfg.sampler} search, {cfg.budget} runs each, seed {cfg.seed}, "
                     f"{cfg.objective} " + (f"(geometric mean) on the tuning set {cfg.tuning_set}" if cfg.tuning_set
                                            else "on the tuning reference"))
    for col in ("case", "start", "best", "best run"):
        table.add_column(col)
    for r in out["results"]:
        table.add_row(r["case"], fmt(r["start_value"]), fmt(r["best_value"]), str(r["best_index"]))
    console.print(table)
    for r in out["results"]:
        console.print(escape(f"# {r['case']} ({law_label(r['controller'])})\n{snippet(r)}"))


def bench_result(results: dict) -> None:
    """Three lines: fuzzy inference, the control step and the Monte Carlo."""
    f, s, m = results["fis"], results["step"], results["montecarlo"]
    console.print(f"fis: {f['speedup']:.0f}x scikit-fuzzy ({f['ours_us']:.2f} us vs {f['skfuzzy_us']:.0f} us), "
                  f"max diff {f['max_abs_diff']:.2g}")
    console.print(f"step: {s['closed_loop_us']:.1f} us closed loop = {s['ratio_to_mj_step']:.2f} x mj_step "
                  f"({s['mj_step_us']:.2f} us); with logging {s['with_logging_us']:.1f} us")
    console.print(f"montecarlo: {m['runs']} x {m['sim_seconds_each']:g} s in {m['wall_seconds']:.1f} s, "
                  f"peak {m['peak_rss_mb']:.0f} MB")
