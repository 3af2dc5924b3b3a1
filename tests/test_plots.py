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
