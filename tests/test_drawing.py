"""Figures drawn by a process of their own (:class:`afismc.plots.Drawer`): the same files as drawn
here, written whole, none after the command stopped; and a case's .npz as numpy reads it."""

import os
import time

import numpy as np
import pytest

from afismc import plots
from afismc.signals import Q_DES_RAD, Q_RAD, TAU_CMD_NM, ctrl


def _run(name="a"):
    t = np.arange(2000) * 1e-3
    q = np.sin(np.outer(t, [1.0, 2.0, 3.0]))
    sig = {Q_RAD: q + 1e-3, Q_DES_RAD: q, TAU_CMD_NM: 5 * q, ctrl("s"): q - 0.5}
    return plots.PlotRun(name, f"{name}: a test run", t, sig)


def _pid(_):
    return os.getpid()


def _slow_file(path):
    time.sleep(1.5)
    path.write_text("written")
    return path


@pytest.mark.quick
def test_a_worker_draws_the_same_figure_as_this_process_in_another_process(tmp_path):
    here = plots.Drawer(0)
    assert here.submit(_pid, 0).result() == os.getpid()
    plots.case_figure(_run(), tmp_path / "here.png")
    with plots.Drawer(1) as worker:
        assert worker.submit(_pid, 0).result() != os.getpid()
        job = worker.submit(plots.case_figure, _run(), tmp_path / "there.png")
        cmp = worker.submit(plots.compare_figure, [_run("a"), _run("b")], tmp_path / "c.png", "two")
    assert job.result() == tmp_path / "there.png" and cmp.result() == tmp_path / "c.png"
    assert (tmp_path / "here.png").read_bytes() == (tmp_path / "there.png").read_bytes()


@pytest.mark.quick
def test_a_failing_figure_raises_where_its_result_is_asked_for(tmp_path):
    bad = plots.PlotRun("x", "x", np.arange(3.0), {})          # no q: the figure cannot be drawn
    for n in (0, 1):
        with plots.Drawer(n) as d:
            job = d.submit(plots.case_figure, bad, tmp_path / "x.png")
            with pytest.raises(KeyError):
                job.result()
    assert not (tmp_path / "x.png").exists()


def test_stopped_by_an_exception_the_workers_write_nothing_more(tmp_path):
    target = tmp_path / "late.txt"
    with pytest.raises(RuntimeError):
        with plots.Drawer(1) as d:
            d.submit(_slow_file, target)
            time.sleep(0.3)                             # the worker has started on it
            raise RuntimeError("interrupted")
    time.sleep(2.0)
    assert not target.exists()


@pytest.mark.quick
def test_a_case_npz_is_what_numpy_reads_back(tmp_path):
    from afismc.experiment import load_experiment
    from afismc.sim.simulate import run_case

    case = load_experiment("ramp").cases[2]
    res = run_case(case)
    path = res.write_npz(tmp_path / "c.npz")
    with np.load(path) as back:
        assert sorted(back.files) == sorted(["t_s", *res.signals])
        assert np.array_equal(back["t_s"], res.t_s)
        for k, v in res.signals.items():
            assert np.array_equal(back[k], v, equal_nan=True) and back[k].dtype == v.dtype


def test_a_reused_case_figure_is_the_new_figure_to_the_byte(tmp_path):
    """A case figure drawn on the emptied figure of an earlier case of its layout is the PNG a new
    figure gives, byte for byte, whatever was drawn before (other data, other layouts between)."""
    rng = np.random.default_rng(5)

    def run(scale, with_gains):
        r = _run()
        sig = {k: v * scale + rng.normal(0, 1e-3, v.shape) for k, v in r.signals.items()}
        if with_gains:
            sig[ctrl("kp")], sig[ctrl("ki")] = 40 + sig[Q_RAD], 400 - sig[Q_RAD]
        return plots.PlotRun("r", f"scale {scale}", r.t_s, sig)

    runs = [run(1.0, True), run(30.0, False), run(0.01, True), run(-5.0, False), run(2.0, True)]
    fresh = []
    for i, r in enumerate(runs):
        plots._FIGURES.clear()
        fresh.append(plots.case_figure(r, tmp_path / f"new{i}.png").read_bytes())
    plots._FIGURES.clear()
    for i, r in enumerate(runs):
        assert plots.case_figure(r, tmp_path / f"again{i}.png").read_bytes() == fresh[i], i
    assert len(plots._FIGURES) == 2 and fresh[0] != fresh[2]
