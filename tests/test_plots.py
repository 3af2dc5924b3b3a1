"""The figures' line decimation keeps what a person sees: every bucket's extremes, in time order."""

import numpy as np

from afismc.plots import envelope


def test_the_envelope_keeps_every_buckets_extremes_in_order():
    rng = np.random.default_rng(3)
    t = np.arange(10_007) * 1e-3
    y = np.cumsum(rng.normal(size=t.size))
    y[5000] = 1e3                                   # a spike a plain subsample would miss
    y[7001] = np.nan
    te, ye = envelope(t, y, max_points=500)
    assert len(te) <= 500 + 10_007 // 250 and np.all(np.diff(te) > 0)
    assert 1e3 in ye and np.isnan(ye).sum() <= 1
    size = 10_007 // 250
    for b in range(250):
        chunk = y[b * size:(b + 1) * size]
        kept = ye[(te >= t[b * size]) & (te <= t[(b + 1) * size - 1])]
        assert np.nanmax(chunk) == np.nanmax(kept) and np.nanmin(chunk) == np.nanmin(kept)
    short_t, short_y = envelope(t[:300], y[:300], max_points=500)
    assert np.array_equal(short_y, y[:300])          # short lines are drawn whole


def test_the_comparison_of_a_seven_joint_arm_is_a_grid_with_the_tool_error(tmp_path):
    """7 joints: 3 panels a row (it was one strip 31 in wide), and a panel of the tool point's
    distance from its reference where the runs record one; without a tool point, none."""
    from types import SimpleNamespace

    import matplotlib.image as mpimg

    from afismc import plots
    from afismc.signals import Q_DES_RAD, Q_RAD, TIP_DES_M, TIP_M

    t = np.linspace(0, 1, 1001)
    q = np.sin(np.outer(t, np.arange(1, 8)))

    def run(name, tip):
        sig = {Q_RAD: q + 1e-3, Q_DES_RAD: q, TIP_M: tip + 2e-3, TIP_DES_M: tip}
        return SimpleNamespace(t_s=t, signals=sig, case=SimpleNamespace(name=name),
                               e_rad=lambda: sig[Q_RAD] - sig[Q_DES_RAD])

    tip = np.zeros((len(t), 3))
    path = plots.compare_figure([run("a", tip), run("b", tip)], tmp_path / "c.png", "seven")
    h, w = mpimg.imread(path).shape[:2]
    assert w == round(3 * 4.4 * 90) and h == round(3 * 2.9 * 90)           # 8 panels: 3 rows of 3
    path = plots.compare_figure([run("a", tip * np.nan)], tmp_path / "d.png", "no tool")
    h, w = mpimg.imread(path).shape[:2]
    assert w == round(3 * 4.4 * 90) and h == round(3 * 2.9 * 90)           # 7 panels: still 3 rows
    fig_rows = []
    orig = plots.subplots

    def spy(nrows=1, ncols=1, **kw):
        fig_rows.append((nrows, ncols))
        return orig(nrows, ncols, **kw)

    plots.subplots = spy
    try:
        plots.compare_figure([run("a", tip)], tmp_path / "e.png", "t")
        sig = run("a", tip)
        sig.signals = {k: v[:, :2] if v.shape[1] == 7 else v for k, v in sig.signals.items()}
        plots.compare_figure([sig], tmp_path / "f.png", "two joints and the tool")
    finally:
        plots.subplots = orig
    assert fig_rows == [(3, 3), (1, 3)]
