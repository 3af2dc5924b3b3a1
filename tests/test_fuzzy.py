"""The fuzzy systems: rule data vs the thesis, and the evaluator vs scikit-fuzzy."""

import numpy as np
import pytest
from skfuzzy import control as ctrl

from afismc.controllers import fuzzy

# Tables 3.4 and 3.5 typed again from the thesis, rows de = NB..PB, columns e = NB..PB.
TABLE_3_4 = """
Z  Z  Z  PS PM
Z  PS PS PS PM
Z  PS PM P  PB
PM P  P  P  PB
PM P  PB PB PB
"""
TABLE_3_5 = """
PB Z  PM PS Z
PB P  P  PM Z
P  P  PM PS Z
PM P  PS PS Z
PM PS Z  Z  Z
"""
LABELS = ("NB", "N", "Z", "P", "PB")


def _cells(text):
    rows = [r.split() for r in text.strip().splitlines()]
    return {(LABELS[i], LABELS[j]): rows[i][j] for i in range(5) for j in range(5)}   # (de, e)


@pytest.mark.parametrize("table, typed", [(fuzzy.KP_TABLE, TABLE_3_4), (fuzzy.KI_TABLE, TABLE_3_5)],
                         ids=["Table3.4_Kp", "Table3.5_Ki"])
def test_all_25_cells(table, typed):
    cells = _cells(typed)
    assert len(cells) == 25
    for (de, e), out in cells.items():
        assert table[de][e] == out, f"de={de}, e={e}"


def test_rules_wired_to_cells():
    """At the peak of each (e, de) cell only that rule fires, so the output is its set's centroid."""
    sys2 = fuzzy.fis2()
    peaks = fuzzy.triangle_vertices(fuzzy.Universe(), 5)[:, 1]
    out_vertices = fuzzy.triangle_vertices(fuzzy.Universe(), 5)
    for i, de in enumerate(LABELS):
        for j, e in enumerate(LABELS):
            kp, ki = sys2(np.array(peaks[j]), np.array(peaks[i]))
            for value, table in ((kp, fuzzy.KP_TABLE), (ki, fuzzy.KI_TABLE)):
                a, b, c = out_vertices[fuzzy.FIS2_OUTPUT_SETS.index(table[de][e])]
                centroid = (a + b + c) / 3
                assert value == pytest.approx(centroid, abs=1e-12)


def test_fis1_table_3_3_is_monotone():
    assert list(fuzzy.FIS1_RULES) == list(fuzzy.FIS1_INPUT_SETS)
    assert list(fuzzy.FIS1_RULES.values()) == list(fuzzy.FIS1_OUTPUT_SETS)
    s = np.linspace(-0.012, 0.012, 501)
    (y,) = fuzzy.fis1()(s)
    assert np.all(np.diff(y) >= -1e-15) and y[0] < 0 < y[-1]
    assert fuzzy.fis1()(np.array(0.0))[0] == pytest.approx(0.0, abs=1e-15)


def test_erratum_rule_list_antecedents_and_ki_cell():
    """The printed list's 2nd, 9th and 10th rules have mislabelled antecedents; after relabelling,
    it agrees with the tables except e=Z, de=NB, where the list says ki=PB and Table 3.5 PM."""
    printed = list(fuzzy.RULE_LIST_AS_PRINTED)
    assert len(printed) == 25
    assert (printed[1][:2], printed[8][:2], printed[9][:2]) == (("Z", "NB"), ("P", "Z"), ("PB", "Z"))
    fixed = list(printed)
    fixed[1] = ("N", "NB") + printed[1][2:]
    fixed[8] = ("P", "N") + printed[8][2:]
    fixed[9] = ("PB", "N") + printed[9][2:]
    assert len({r[:2] for r in printed}) < 25           # as printed, some cells are missing
    assert len({r[:2] for r in fixed}) == 25            # relabelled, every cell once
    disagreements = [(e, de, kp, ki) for e, de, kp, ki in fixed
                     if (fuzzy.KP_TABLE[de][e], fuzzy.KI_TABLE[de][e]) != (kp, ki)]
    assert disagreements == [("Z", "NB", "Z", "PB")]
    assert fuzzy.KI_TABLE["NB"]["Z"] == "PM"            # the table's value is the one used
    assert ("Z", "NB", "Z", "PM") in fuzzy.fis2_rules()


def _skfuzzy_outputs(system, X):
    cs, ins, outs = fuzzy.to_skfuzzy(system)
    sim = ctrl.ControlSystemSimulation(cs)
    ref = np.empty((len(X), len(outs)))
    for k, x in enumerate(X):
        for label, v in zip(ins, x):
            sim.input[label] = v
        sim.compute()
        ref[k] = [sim.output[o] for o in outs]
    return ref


def _inputs(rng, n, n_in):
    X = rng.uniform(-0.015, 0.015, (n, n_in))         # about a third beyond the universe
    X[:20] = 0.0
    X[20:40] = 0.01                                     # edges and set vertices exactly
    X[40:60] = fuzzy.triangle_vertices(fuzzy.Universe(), 5)[rng.integers(0, 5, (20, n_in)), 1]
    return X


@pytest.mark.parametrize("which, n", [("fis1", 1000), ("fis2", 250),
                                      pytest.param("fis2", 2000, marks=pytest.mark.slow)])
def test_exact_against_skfuzzy(which, n):
    """Against scikit-fuzzy at the edges, the set vertices and random inputs (a third beyond the
    universe); FIS-2 through scikit-fuzzy costs 33 ms an input, so make test draws 250 of them
    (60 of those the edges and vertices) and the slow suite 2,000."""
    rng = np.random.default_rng(7)
    system = fuzzy.fis1() if which == "fis1" else fuzzy.fis2()
    X = _inputs(rng, n, system.n_inputs)
    ours = np.stack(system(*X.T), axis=-1)
    ref = _skfuzzy_outputs(system, X)
    assert np.abs(ours - ref).max() <= 1e-9
    assert np.mean(np.abs(X) > 0.01) > 0.2             # inputs outside the universe were tested


def _adversarial(u_in: fuzzy.Universe, n_pieces: int, rng) -> np.ndarray:
    """Random inputs (a tenth beyond each edge), every piece's two ends from both sides and its
    middle, the universe's edges, far beyond them, and zero."""
    span = u_in.hi - u_in.lo
    ends = u_in.lo + span * np.arange(n_pieces + 1) / n_pieces
    return np.concatenate([rng.uniform(u_in.lo - 0.1 * span, u_in.hi + 0.1 * span, 200_000), ends,
                           np.nextafter(ends, -np.inf), np.nextafter(ends, np.inf), ends[:-1] + 0.5 * span / n_pieces,
                           [u_in.lo, u_in.hi, 10 * u_in.lo, 10 * u_in.hi, 0.0, -np.inf, np.inf]])


@pytest.mark.parametrize("u_in, u_out", [
    (fuzzy.Universe(), fuzzy.Universe()),                                     # Table 3.3 as AFISMC runs it
    (fuzzy.Universe(-2.0, 3.0, 61), fuzzy.Universe(-1.0, 1.0, 481)),           # lopsided, fine output
    (fuzzy.Universe(-1.0, 1.0, 1201), fuzzy.Universe(-0.5, 0.5, 13))])         # coarse output
def test_fis1_pieces_are_the_kernel_at_random_and_adversarial_inputs(u_in, u_out):
    """FIS-1's piecewise rational form (what the laws evaluate) against the compiled kernel (the
    oracle, FuzzySystem.exact) within 1e-13 of the output's half-width, at 200,000 random inputs,
    every piece boundary from both sides, the middles, the edges and beyond (clipping), and the
    kernel's NaN -> 0; a grid of (n_sets - 1) x (output samples between peaks) pieces."""
    system = fuzzy.fis1(u_in, u_out)
    pieces = system.pieces
    n = 6 * ((u_out.n_points - 1) // 6)
    assert pieces is not None and pieces.shape == (1 + n, 7) and pieces[0, 2] == n
    x = _adversarial(u_in, n, np.random.default_rng(11))
    got, want = system(x)[0], system.exact(x)[0]
    assert np.abs(got - want).max() <= fuzzy.PIECEWISE_TOLERANCE * 0.5 * (u_out.hi - u_out.lo)
    assert system(np.array([np.nan]))[0][0] == system.exact(np.array([np.nan]))[0][0] == 0.0
    assert not pieces.flags.writeable


def test_fis1_pieces_are_refused_where_they_miss_the_kernel_and_the_law_keeps_the_kernel(monkeypatch):
    """A table that misses the kernel by more than the tolerance is not used (None): the system
    and the compiled law fall back to the kernel (SWITCH_FUZZY)."""
    from types import SimpleNamespace

    from afismc.controllers import ismc

    system = fuzzy.fis1(fuzzy.Universe(-0.3, 0.3, 241))
    monkeypatch.setattr(fuzzy, "PIECEWISE_TOLERANCE", -1.0)
    assert fuzzy.piecewise_table(system) is None
    monkeypatch.setattr(fuzzy.FuzzySystem, "pieces", property(lambda self: None))
    x = np.linspace(-0.4, 0.4, 101)
    assert np.array_equal(system(x)[0], system.exact(x)[0])
    params = ismc.ismc_params(ismc.ISMCConfig(), SimpleNamespace(n_joints=3, dt_s=1e-3), fis1=system)
    assert params.switch_mode == ismc.SWITCH_FUZZY
    monkeypatch.undo()
    params = ismc.ismc_params(ismc.ISMCConfig(), SimpleNamespace(n_joints=3, dt_s=1e-3), fis1=system)
    assert params.switch_mode == ismc.SWITCH_FUZZY_PIECES


def test_exact_on_other_universe():
    rng = np.random.default_rng(3)
    u = fuzzy.Universe(-2.0, 3.0, 61)
    system = fuzzy.fis2(u, u, fuzzy.Universe(0.0, 1.0, 41), fuzzy.Universe(-1.0, 1.0, 81))
    X = rng.uniform(-3, 4, (200, 2))
    assert np.abs(np.stack(system(*X.T), -1) - _skfuzzy_outputs(system, X)).max() <= 1e-9


def test_batch_shape():
    system = fuzzy.fis2()
    e = np.zeros((7, 3))
    kp, ki = system(e, e)
    assert kp.shape == ki.shape == (7, 3)


def test_universe_sampling_must_hit_vertices():
    with pytest.raises(ValueError, match="n_points = 100"):
        fuzzy.fis1(fuzzy.Universe(n_points=100))


def test_fis1_pieces_are_kept_in_the_cache_folder_and_a_bad_file_there_is_fitted_again(monkeypatch, tmp_path):
    """The fit is read back from the kernels' cache folder, bit for bit; a file there that
    misses the kernel (edited coefficients) or is no table is fitted again and replaced."""
    monkeypatch.setattr(fuzzy, "cache_root", lambda: tmp_path)
    system = fuzzy.fis1(fuzzy.Universe(-0.7, 0.7, 121))
    fitted = fuzzy.piecewise_table(system)
    files = list(tmp_path.glob("fis-pieces-*.npy"))
    assert fitted is not None and len(files) == 1
    assert np.array_equal(np.load(files[0]), fitted)
    calls = []
    real_fit = fuzzy._fit
    monkeypatch.setattr(fuzzy, "_fit", lambda s: calls.append(1) or real_fit(s))
    assert np.array_equal(fuzzy.piecewise_table(system), fitted) and calls == []      # read, not fitted
    bad = fitted.copy()
    bad[5, 0] += 1e-3
    np.save(files[0], bad)
    assert np.array_equal(fuzzy.piecewise_table(system), fitted) and calls == [1]
    assert np.array_equal(np.load(files[0]), fitted)
    files[0].write_bytes(b"not a table")
    assert np.array_equal(fuzzy.piecewise_table(system), fitted) and calls == [1, 1]
    other = fuzzy.fis1(fuzzy.Universe(-0.7, 0.7, 241))
    fuzzy.piecewise_table(other)
    assert len(list(tmp_path.glob("fis-pieces-*.npy"))) == 2                # another system, another file


def _diagonals(u0: fuzzy.Universe, u1: fuzzy.Universe, n0: int, n1: int, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Points on both diagonals of every input cell (n0 x n1 cells, their memberships a = b and
    a = 1 - b, where FIS-2's pieces are halved), at every piece boundary along them from both sides
    and between them."""
    t = np.arange(g + 1) / g
    t = np.concatenate([t, np.nextafter(t, -np.inf), np.nextafter(t, np.inf), t[:-1] + 0.5 / g])
    c0, c1, tt = np.meshgrid(np.arange(n0), np.arange(n1), t, indexing="ij")
    w0, w1 = (u0.hi - u0.lo) / n0, (u1.hi - u1.lo) / n1
    x0 = np.concatenate([u0.lo + (c0 + tt) * w0] * 2).ravel()
    x1 = np.concatenate([u1.lo + (c1 + tt) * w1, u1.lo + (c1 + 1.0 - tt) * w1]).ravel()
    return x0, x1


@pytest.mark.parametrize("universes", [
    (fuzzy.Universe(),) * 4,                                                   # Tables 3.4/3.5 as AFISMC runs them
    (fuzzy.Universe(-2.0, 3.0, 61), fuzzy.Universe(-1.0, 0.5, 81), fuzzy.Universe(0.0, 1.0, 41),
     fuzzy.Universe(-1.0, 1.0, 81)),                                           # lopsided; outputs on two grids
    (fuzzy.Universe(-1.0, 1.0, 21), fuzzy.Universe(-0.5, 0.5, 41), fuzzy.Universe(-1.0, 1.0, 13),
     fuzzy.Universe(-1.0, 1.0, 13))])                                          # an odd grid (3), made even
def test_fis2_pieces_are_the_kernel_at_random_and_adversarial_inputs(universes):
    """FIS-2's piecewise rational form (what AFISMC and the fuzzy PIDs evaluate) against the
    compiled kernel (FuzzySystem.exact) within 1e-13 of each output's half-width: random pairs of
    inputs (a tenth beyond the edges), the lattice of every piece's corners, points on both
    diagonals of every input cell (the lines a = b and a + b = 1 that halve the pieces), every
    boundary from both sides, the edges and far beyond; NaN inputs give the kernel's output."""
    u0, u1, uk, ui = universes
    system = fuzzy.fis2(*universes)
    pieces = system.pieces
    assert pieces is not None and not pieces.flags.writeable
    g = int(pieces[0, 6])
    steps = [(u.n_points - 1) // 4 for u in (uk, ui)]
    assert g % 2 == 0 and all(g % s == 0 for s in steps) and g <= 2 * int(np.lcm.reduce(steps))
    p0, p1 = 4 * g, 4 * g
    rng = np.random.default_rng(13)
    a0, a1 = _adversarial(u0, p0, rng), _adversarial(u1, p1, rng)
    x0 = [a0, rng.permutation(a0)]
    x1 = [rng.choice(a1, a0.size), rng.choice(a1, a0.size)]
    l0, l1 = np.meshgrid(u0.lo + (u0.hi - u0.lo) * np.arange(p0 + 1) / p0,
                         u1.lo + (u1.hi - u1.lo) * np.arange(p1 + 1) / p1, indexing="ij")
    d0, d1 = _diagonals(u0, u1, 4, 4, g)
    x0 = np.concatenate(x0 + [l0.ravel(), d0])
    x1 = np.concatenate(x1 + [l1.ravel(), d1])
    got, want = np.stack(system(x0, x1), -1), np.stack(system.exact(x0, x1), -1)
    half = np.array([0.5 * (uk.hi - uk.lo), 0.5 * (ui.hi - ui.lo)])
    assert np.all(np.abs(got - want) <= fuzzy.PIECEWISE_TOLERANCE * half)
    assert np.mean((x0 < u0.lo) | (x0 > u0.hi)) > 0.05 and np.mean((x1 < u1.lo) | (x1 > u1.hi)) > 0.05
    nan = np.array([np.nan, 0.0, np.nan]), np.array([0.0, np.nan, np.nan])
    assert np.array_equal(np.stack(system(*nan)), np.stack(system.exact(*nan)))


def test_fis2_pieces_are_refused_where_they_miss_the_kernel_and_the_laws_keep_the_kernel(monkeypatch):
    """A table that misses the kernel by more than the tolerance is not used: the system, AFISMC's
    parameters and a fuzzy PID's schedule carry no pieces (the kernel runs); else they carry them."""
    from types import SimpleNamespace

    from afismc.controllers import ismc, schedule

    u = fuzzy.Universe(-0.3, 0.3, 121)
    ctx = SimpleNamespace(n_joints=2, dt_s=1e-3)
    monkeypatch.setattr(fuzzy, "PIECEWISE_TOLERANCE", -1.0)
    system = fuzzy.fis2(u, u, u, u)
    assert system.pieces is None and fuzzy.piecewise_table2(system) is None
    x = np.linspace(-0.4, 0.4, 101)
    assert np.array_equal(np.stack(system(x, x[::-1])), np.stack(system.exact(x, x[::-1])))
    p = ismc.ismc_params(ismc.ISMCConfig(), ctx, fis2=system, e_scale_rad=(0.1,), de_scale_rad_s=(1.0,))
    assert p.fis2_pieces is fuzzy.NO_PIECES2
    assert schedule.fis2_schedule(schedule.ScheduleConfig(universe=u), ctx).fis2_pieces is fuzzy.NO_PIECES2
    monkeypatch.undo()
    fuzzy._pieces2_of.cache_clear()
    system = fuzzy.fis2(u, u, u, u)
    p = ismc.ismc_params(ismc.ISMCConfig(), ctx, fis2=system, e_scale_rad=(0.1,), de_scale_rad_s=(1.0,))
    assert p.fis2_pieces is system.pieces and p.fis2_pieces.shape[0] > 1
    assert schedule.fis2_schedule(schedule.ScheduleConfig(universe=u), ctx).fis2_pieces.shape[0] > 1


def test_fis2_pieces_are_kept_in_the_cache_folder_and_a_bad_file_there_is_fitted_again(monkeypatch, tmp_path):
    """FIS-2's table is read back from the cache folder bit for bit (checked at a point of every
    piece, cheaper than a new fit's check); a file whose coefficients were edited (in a square's
    row or in a diagonal's second half) or that is no table is fitted again and replaced."""
    monkeypatch.setattr(fuzzy, "cache_root", lambda: tmp_path)
    u = fuzzy.Universe(-0.7, 0.7, 41)
    system = fuzzy.fis2(u, u, u, u)
    fitted = fuzzy.piecewise_table2(system)
    files = list(tmp_path.glob("fis-pieces-*.npy"))
    assert fitted is not None and len(files) == 1 and np.array_equal(np.load(files[0]), fitted)
    calls = []
    real_fit = fuzzy._fit2
    monkeypatch.setattr(fuzzy, "_fit2", lambda s, g: calls.append(1) or real_fit(s, g))
    assert np.array_equal(fuzzy.piecewise_table2(system), fitted) and calls == []
    scale = np.abs(fitted[1:]).max(axis=0)
    for row, column in ((7, 0), (fitted.shape[0] - 1, 10), (fitted.shape[0] - 3, 16 + 3)):
        bad = fitted.copy()
        bad[row, column] += 1e-6 * scale[column]
        np.save(files[0], bad)
        n = len(calls)
        assert np.array_equal(fuzzy.piecewise_table2(system), fitted) and len(calls) == n + 1, (row, column)
        assert np.array_equal(np.load(files[0]), fitted)
    files[0].write_bytes(b"not a table")
    assert np.array_equal(fuzzy.piecewise_table2(system), fitted) and len(calls) == 4
