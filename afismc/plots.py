"""PNG plots of runs (matplotlib).

Figures are :class:`matplotlib.figure.Figure` objects drawn by their own Agg canvas, not through
``pyplot``: importing or calling afismc never chooses or changes the caller's matplotlib backend,
and no figure stays registered with ``pyplot`` after it is saved.  Matplotlib is not loaded by
importing this module (:func:`subplots` loads it, at the first figure).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from afismc.files import atomic
from afismc.signals import (
    KI,
    KP,
    Q_DES_RAD,
    Q_RAD,
    TAU_CMD_NM,
    TAU_NOMINAL,
    TAU_SWITCHING,
    TIP_DES_M,
    TIP_M,
    S,
    ctrl,
    is_ctrl,
    law_name,
)

#: the controller signals the figures draw in their own rows; every other ``ctrl_<name>`` a law
#: records (a user's law's, say) gets a row of its own, named after it
DRAWN_SIGNALS = (ctrl(TAU_NOMINAL), ctrl(TAU_SWITCHING), ctrl(S), ctrl(KP), ctrl(KI))


def other_signals(sig: dict) -> list[str]:
    """The controller signals of ``sig`` (``ctrl_<name>``) outside :data:`DRAWN_SIGNALS`, sorted."""
    return sorted(k for k in sig if is_ctrl(k) and k not in DRAWN_SIGNALS)


#: points per drawn line at most: a figure panel is a few hundred pixels wide, and a 10 s run at
#: 1 kHz has 10,000 samples a signal (drawing them all was most of a small experiment's time)
MAX_POINTS = 2000


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` cut to at most about ``max_points`` points that keep each bucket's smallest and
    largest sample, in time order: a line drawn from them covers the same pixels as the full one
    (chattering and spikes stay visible, unlike plain subsampling).  NaN samples are kept as NaN."""
    t, y = np.asarray(t), np.asarray(y, dtype=float)
    n = len(y)
    buckets = max(1, max_points // 2)
    if n <= 2 * buckets:
        return t, y
    size = n // buckets
    m = size * buckets
    yb = y[:m].reshape(buckets, size)
    filled = np.where(np.isnan(yb), np.inf, yb)
    lo = np.argmin(filled, axis=1)
    hi = np.argmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    base = np.arange(buckets) * size
    idx = np.stack([base + first, base + second], axis=1).ravel()
    idx = np.concatenate([idx, np.arange(m, n)])         # the samples after the last whole bucket
    return t[idx], y[idx]


def _line(ax, t, y, *args, **kwargs):
    ax.plot(*envelope(t, y), *args, **kwargs)


def _margins(fig, left_in: float = 0.85, right_in: float = 0.75, top_in: float = 0.8, bottom_in: float = 0.5,
             hspace: float = 0.3, wspace: float = 0.45) -> None:
    """Fixed margins, in inches (the labels' room), instead of ``tight_layout``, which measured
    every text of a figure of many panels (half of a case figure's time)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left_in / w, right=1 - right_in / w, top=1 - top_in / h, bottom=bottom_in / h,
                        hspace=hspace, wspace=wspace)


@dataclass(frozen=True)
class PlotRun:
    """What the figures draw of one run, and all a drawing process is sent: the case's name, its
    figure's title, the tick times ``t_s`` (s) and the drawn signals (:mod:`afismc.signals` names)."""
    name: str
    title: str
    t_s: np.ndarray
    signals: dict

    def e_rad(self) -> np.ndarray:
        """Tracking error e = q - q_d, rad, (n_ticks, n)."""
        return self.signals[Q_RAD] - self.signals[Q_DES_RAD]


#: the signals a figure may draw besides the controller's own (``ctrl_<name>``)
_DRAWN = (Q_RAD, Q_DES_RAD, TAU_CMD_NM, TIP_M, TIP_DES_M)


def plot_run(result) -> PlotRun:
    """The :class:`PlotRun` of a :class:`afismc.sim.results.RunResult` (itself if it is one)."""
    if isinstance(result, PlotRun):
        return result
    from afismc.config import law_label

    c = result.case
    title = f"{c.name}: {law_label(c.controller)}, belief {c.belief}, uncertainty {c.uncertainty.label()}"
    if result.metrics:
        title += f"  -  RMS {result.metrics['rms_rad']:.3g} rad"
    if result.error:
        title += f"  -  FAILED: {result.error}"
    return PlotRun(c.name, title, result.t_s,
                   {k: v for k, v in result.signals.items() if k in _DRAWN or is_ctrl(k)})


def case_figure(result, path: Path) -> Path:
    """theta_d and theta per joint, e, tau (with nominal and switching parts), s, scheduled gains,
    and a row for each other signal the law records (``result``: a RunResult or its :class:`PlotRun`)."""
    run = plot_run(result)
    sig, t = run.signals, run.t_s
    n = sig[Q_RAD].shape[1]
    rows = [("q", "angle (rad)"), ("e", "error e = q - q_d (rad)"), ("tau", "torque (N m)")]
    if ctrl(S) in sig:
        rows.append(("s", "sliding variable s (rad/s)"))
    if ctrl(KP) in sig:
        rows.append(("gains", "scheduled gains"))
    rows += [(k, law_name(k)) for k in other_signals(sig)]
    key = (tuple(k for k, _ in rows), n)
    fig, axes, twins = _FIGURES.pop(key, None) or _case_axes(rows, n)
    for j in range(n):
        for r, (key_r, _) in enumerate(rows):
            ax = axes[r, j]
            if key_r == "q":
                _line(ax, t, sig[Q_DES_RAD][:, j], "k--", lw=1, label="q_d")
                _line(ax, t, sig[Q_RAD][:, j], lw=1.2, label="q")
            elif key_r == "e":
                _line(ax, t, sig[Q_RAD][:, j] - sig[Q_DES_RAD][:, j], lw=1)
            elif key_r == "tau":
                _line(ax, t, sig[TAU_CMD_NM][:, j], lw=1.2, label="tau")
                if ctrl(TAU_NOMINAL) in sig:
                    _line(ax, t, sig[ctrl(TAU_NOMINAL)][:, j], lw=0.8, label="tau_0 (nominal)")
                if ctrl(TAU_SWITCHING) in sig:
                    _line(ax, t, sig[ctrl(TAU_SWITCHING)][:, j], lw=0.8, label="tau_1 (switching)")
            elif key_r == "s":
                _line(ax, t, sig[ctrl(S)][:, j], lw=1)
            elif key_r == "gains":
                _line(ax, t, sig[ctrl(KP)][:, j], lw=1, label="Kp (1/s)")
                _line(twins[j], t, sig[ctrl(KI)][:, j], "C1", lw=1, label="Ki (1/s^2)")
            elif is_ctrl(key_r):
                _line(ax, t, sig[key_r][:, j], lw=1)
            if j == n - 1 and key_r in ("q", "tau", "gains"):
                ax.legend(fontsize=7, loc="best")
    for ax in fig.axes:
        ax.relim()
        ax.autoscale_view()
    fig.suptitle(run.title, fontsize=10)
    try:
        save_png(fig, path, 90)
    finally:
        for ax in fig.axes:                   # emptied for the next case of this layout
            for line in list(ax.lines):
                line.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            ax.set_prop_cycle(None)
        _FIGURES[key] = (fig, axes, twins)
    return path


#: an emptied case figure of each layout (its rows' signals, the joints), drawn again by the next
#: case of that layout: its axes and ticks are made once (measured on the ramp's cases: 0.57 of a
#: new figure's CPU time, AFISMC's 0.98 s against 0.57 s; the same PNG to the byte); taken out
#: while a figure is drawn, so two threads never share one
_FIGURES: dict = {}


def _case_axes(rows: list, n: int):
    """A new, empty case figure: its axes (rows x joints), the gains row's twin axes, the labels."""
    fig, axes = subplots(len(rows), n, figsize=(4.2 * n, 2.3 * len(rows)), sharex=True, squeeze=False)
    twins = {}
    for j in range(n):
        for r, (key, label) in enumerate(rows):
            ax = axes[r, j]
            if key == "gains":
                twins[j] = ax.twinx()
                twins[j].set_ylabel("Ki (1/s^2)", color="C1")
            if j == 0:
                ax.set_ylabel(label)
            if r == 0:
                ax.set_title(f"joint {j + 1}")
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    _margins(fig)
    return fig, axes, twins


#: panels per row of the comparison figure (a 7-joint arm gets 3 rows, not one strip 31 in wide)
COMPARE_COLUMNS = 3


def compare_figure(results, path: Path, title: str) -> Path:
    """Tracking error of every case, one panel per joint (at most :data:`COMPARE_COLUMNS` a row),
    and the tool point's distance from its reference (mm) where the cases record one."""
    n = results[0].signals[Q_RAD].shape[1]
    tool = [r for r in results if TIP_M in r.signals and TIP_DES_M in r.signals
            and np.isfinite(r.signals[TIP_M]).all() and np.isfinite(r.signals[TIP_DES_M]).all()]
    panels = n + (1 if tool else 0)
    cols = min(panels, COMPARE_COLUMNS)
    rows = -(-panels // cols)
    fig, axes = subplots(rows, cols, figsize=(4.4 * cols, 2.9 * rows), squeeze=False, sharex=True)
    flat = axes.ravel()
    for res in results:
        e = res.e_rad()
        for j in range(n):
            _line(flat[j], res.t_s, e[:, j], lw=1, label=_name(res))
    for j in range(n):
        flat[j].set_title(f"joint {j + 1}: e = q - q_d (rad)", fontsize=9)
    if tool:
        ax = flat[n]
        for res in tool:
            d_mm = 1e3 * np.linalg.norm(res.signals[TIP_M] - res.signals[TIP_DES_M], axis=1)
            _line(ax, res.t_s, d_mm, lw=1, label=_name(res))
        ax.set_title("tool point: |p - p_d| (mm)", fontsize=9)
    for ax in flat[panels:]:
        ax.set_visible(False)
    for ax in flat[:panels]:
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    for ax in flat[max(0, panels - cols):panels]:      # the bottom panel of each column
        ax.set_xlabel("t (s)")
        ax.xaxis.set_tick_params(labelbottom=True)
    flat[panels - 1].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    _margins(fig, right_in=0.3, top_in=0.55, bottom_in=0.55, wspace=0.3, hspace=0.45)
    save_png(fig, path, 90)
    return path


def _name(run) -> str:
    return run.name if isinstance(run, PlotRun) else run.case.name


def step_figure(results, path: Path, joint: int, title: str) -> Path:
    """Step responses of several cases on one joint (Fig. 4.24 style)."""
    fig, ax = subplots(figsize=(6, 3.6))
    first = results[0]
    ax.plot(first.t_s, first.signals[Q_DES_RAD][:, joint], "k--", lw=1, label="q_d")
    for res in results:
        ax.plot(res.t_s, res.signals[Q_RAD][:, joint], lw=1.2, label=res.case.name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"q{joint + 1} (rad)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_png(fig, path, 90)
    return path


def histogram(values: np.ndarray, path: Path, xlabel: str, title: str) -> Path:
    fig, ax = subplots(figsize=(6, 3.6))
    ax.hist(values, bins=40)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("runs")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_png(fig, path, 90)
    return path


def montecarlo_figure(values: dict, path, title: str):
    """Overlaid histograms of one metric per controller (log-spaced bins)."""
    fig, ax = subplots(figsize=(7, 3.6))
    allv = np.concatenate([np.asarray(v) for v in values.values()])
    bins = np.geomspace(allv.min() * 0.95, allv.max() * 1.05, 40)
    for name, v in values.items():
        ax.hist(v, bins=bins, alpha=0.55, label=f"{name} (median {np.median(v):.3g} rad)")
    ax.set_xscale("log")
    ax.set_xlabel("joint RMS error (rad)")
    ax.set_ylabel("runs")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    save_png(fig, path, 110)
    return path


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], sharex: bool = False,
             sharey: bool = False, squeeze: bool = True, gridspec_kw: dict | None = None):
    """``(figure, axes)`` as ``pyplot.subplots`` gives them (``figsize`` in inches), on a figure of
    its own that no backend or ``pyplot`` state knows of (saved by :func:`save_png`).  Matplotlib is
    imported here, at the first figure: a command that draws nothing never loads it (0.45 s)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=squeeze, gridspec_kw=gridspec_kw)


def save_png(fig, path: Path, dpi: int) -> Path:
    """Save a figure whole or not at all (a temporary name, then a rename)."""
    with atomic(Path(path)) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)


class CaseFigureSink:
    """A case's figure (:func:`case_figure`) as a log sink: handed to a :class:`Drawer` when the run
    ends, closed before the logs' sinks so that a drawing process draws it while this one writes
    the Rerun recording and the data; not drawn for a run a signal cut (the command ends at once)."""

    def __init__(self, drawer: Drawer, path: Path):
        self.drawer, self.path = drawer, Path(path)
        self.job: Future | None = None             # the drawing, once the run has ended
        self.files: dict | None = None             # the run's result.files, where the figure is listed

    def open(self, case, plant, signal_names, context) -> None:
        pass

    def write(self, k0, k1, t_s, signals) -> None:
        pass

    def close(self, result) -> None:
        from afismc import interrupts

        if interrupts.received() is None:
            self.job = self.drawer.submit(case_figure, plot_run(result), self.path)
            self.files = result.files

    def drawn(self, wait: bool) -> None:
        """The figure in its result's ``files["plots"]`` once written (``wait``: waiting for it, a
        failure raised; else only if it is already written)."""
        job = self.job
        if job is not None and self.files is not None and (
                wait or (job.done() and not job.cancelled() and job.exception() is None)):
            self.files["plots"] = [str(job.result())]


class Drawer:
    """Runs figure functions (``submit(fn, *args)`` gives a :class:`concurrent.futures.Future`):
    in this process (``processes=0``) or in worker processes forked when it is made, so that a
    command's figures are drawn on another core while it simulates the next case and writes its logs.

    A worker is sent only what a figure needs (a :class:`PlotRun`, a path) and is forked before
    the command starts any thread (where ``fork`` exists; elsewhere the figures are drawn here).
    It ignores Ctrl-C, which the command handles.  As a context manager it waits for every figure
    on a normal exit; on an exception (an interrupt) it stops its workers at once, so no figure is
    written after the command has said it stopped.
    """

    def __init__(self, processes: int = 0):
        import multiprocessing

        self._pool = None
        if processes > 0 and "fork" in multiprocessing.get_all_start_methods():
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("fork"),
                                             initializer=_drawing_worker)
            self._pool.submit(int)            # forked now (ProcessPoolExecutor forks at the first submit), before
            #                                 any thread of this process; not waited for

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        if self._pool is not None:
            return self._pool.submit(fn, *args)
        done: Future = Future()
        try:
            done.set_result(fn(*args))
        except Exception as exc:                   # raised where the caller asks for the result
            done.set_exception(exc)
        return done

    def stop(self) -> None:
        """Stop the workers now: figures not finished are not written (each is written whole or
        not at all, :func:`save_png`)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if hasattr(pool, "terminate_workers"):                 # Python 3.14
            pool.terminate_workers()
            return
        workers = list((getattr(pool, "_processes", None) or {}).values())    # (no public way before 3.14)
        pool.shutdown(wait=False, cancel_futures=True)
        for w in workers:
            w.terminate()
        for w in workers:
            w.join()

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is not None:
            self.stop()
        elif self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _drawing_worker() -> None:
    """A drawing process's start: Ctrl-C is the command's to handle, SIGTERM ends it; matplotlib
    is imported now, while the command's first case simulates."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401
