"""The thesis's two fuzzy systems (§3.2.2), built with scikit-fuzzy and evaluated exactly and fast.

Rule data (verbatim, in one place):

* :data:`FIS1_RULES`  Table 3.3: sliding variable s -> switching output, monotone NB->LL ... PB->LR.
* :data:`KP_TABLE`, :data:`KI_TABLE`  Tables 3.4 and 3.5: rows de (NB..PB), columns e (NB..PB).
* :data:`RULE_LIST_AS_PRINTED`  the 25 rules listed in §3.2.2.2, exactly as printed (three have
  mislabelled antecedents and one consequent disagrees with Table 3.5; the tables are used).

Membership sets are triangular, evenly spaced over each universe (the end sets are shoulders), as
§3.2.2 Step 2-3 describe.  Inference is Mamdani: AND = min, implication = min (clip), aggregation
= max, centroid defuzzification; inputs beyond a universe are clipped to it.

:class:`FuzzySystem` is the exact evaluator.  It reproduces scikit-fuzzy's
``ControlSystemSimulation`` numerically: scikit-fuzzy samples each output universe, adds the
points where each clipped set meets its cut, and integrates the piecewise-linear interpolant of
the aggregate through those points exactly.  Two implementations, equal to each other and to
scikit-fuzzy to 1e-9 (tests), the second being the one controllers call:

* :meth:`FuzzySystem.reference`: numpy, transcribing that algorithm point by point (every sample
  plus two cut points per set, sorted, trapezoids);
* :meth:`FuzzySystem.__call__`: a compiled (numba) kernel over all elements of a batch in one
  call.  With evenly spaced triangles only two sets overlap between neighbouring peaks, where the
  aggregate is f(u) = max(min(c_i, 1 - u), min(c_j, u)) (u in [0, 1] across the interval).  Its
  interpolant through scikit-fuzzy's points is linear except at the cut points 1 - c_i and c_j
  and at the samples that bracket f's other kinks (u = 1/2, c_i, 1 - c_j); integrating between
  those few points gives the same area and moment as integrating over every sample, and
  intervals where no set fires contribute exactly nothing and are skipped.

FIS-1 (one input) is also a piecewise rational function of its input, and that form is what the
controllers evaluate (:func:`piecewise_table`, :func:`eval_piecewise`): its two firing sets'
memberships are linear in the input between neighbouring peaks, and the aggregate's kinks (the
cut points, the chord across the two edges' crossing) move linearly with them, crossing the
output's samples at a uniform grid of input points (the output's samples between two peaks, per
input interval: 240 pieces for Table 3.3's 7 sets on 241 samples).  Between grid points the area
under the interpolant is a quadratic in the input and its first moment a cubic, so the centroid is
a cubic over a quadratic, fitted once per piece from the exact area and moment (:meth:`FuzzySystem.
reference`'s), then checked against the compiled kernel, which stays the oracle
(:meth:`FuzzySystem.exact`): a system whose pieces do not reproduce it within
:data:`PIECEWISE_TOLERANCE` keeps the kernel.  One evaluation is a clip, a floor and two Horner
polynomials (measured through the vectorised call: 9.4 against 154 ns an input, 16x).

FIS-2 (two inputs) is piecewise rational the same way on a finer partition
(:func:`piecewise_table2`): within an input cell the four rules' activations switch on the cell's
diagonals and middle lines, and the aggregate's kinks cross the outputs' samples on a grid, so the
cell is cut into squares (60 x 60 for Tables 3.4/3.5), those on its diagonals halved, and on each
piece the area is a quadratic and the moment a cubic in the square's coordinates.  The table
(59,520 pieces, 15 MB) is fitted from the kernel's exact areas and moments (0.5 s) and cached like
FIS-1's; AFISMC and the fuzzy PIDs evaluate it (:func:`eval_fis`): 37 against 192 ns an input along
a trajectory (5x), 1.1e-14 of the half-width from the kernel at most.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from afismc.config import param
from afismc.errors import ConfigError, OutputError
from afismc.files import atomic
from afismc.jit import cache_root, module_digest, numba

FIS1_INPUT_SETS = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")
FIS1_OUTPUT_SETS = ("LL", "LM", "LS", "Z", "SR", "MR", "LR")
#: Table 3.3 (the table prints "MM" for NM and the text "ML"/"SL" for LM/LS; same sets).
FIS1_RULES = {"NB": "LL", "NM": "LM", "NS": "LS", "Z": "Z", "PS": "SR", "PM": "MR", "PB": "LR"}

FIS2_INPUT_SETS = ("NB", "N", "Z", "P", "PB")
#: output sets in rising order, read from Table 3.4's middle row (Z, PS, PM, P, PB)
FIS2_OUTPUT_SETS = ("Z", "PS", "PM", "P", "PB")

#: Table 3.4, K_p: KP_TABLE[de][e]
KP_TABLE = {
    "NB": {"NB": "Z", "N": "Z", "Z": "Z", "P": "PS", "PB": "PM"},
    "N": {"NB": "Z", "N": "PS", "Z": "PS", "P": "PS", "PB": "PM"},
    "Z": {"NB": "Z", "N": "PS", "Z": "PM", "P": "P", "PB": "PB"},
    "P": {"NB": "PM", "N": "P", "Z": "P", "P": "P", "PB": "PB"},
    "PB": {"NB": "PM", "N": "P", "Z": "PB", "P": "PB", "PB": "PB"},
}
#: Table 3.5, K_i: KI_TABLE[de][e]
KI_TABLE = {
    "NB": {"NB": "PB", "N": "Z", "Z": "PM", "P": "PS", "PB": "Z"},
    "N": {"NB": "PB", "N": "P", "Z": "P", "P": "PM", "PB": "Z"},
    "Z": {"NB": "P", "N": "P", "Z": "PM", "P": "PS", "PB": "Z"},
    "P": {"NB": "PM", "N": "P", "Z": "PS", "P": "PS", "PB": "Z"},
    "PB": {"NB": "PM", "N": "PS", "Z": "Z", "P": "Z", "PB": "Z"},
}
#: §3.2.2.2's rule list as printed: (e, de, kp, ki)
RULE_LIST_AS_PRINTED = (
    ("NB", "NB", "Z", "PB"), ("Z", "NB", "Z", "Z"), ("Z", "NB", "Z", "PB"), ("P", "NB", "PS", "PS"),
    ("PB", "NB", "PM", "Z"), ("NB", "N", "Z", "PB"), ("N", "N", "PS", "P"), ("Z", "N", "PS", "P"),
    ("P", "Z", "PS", "PM"), ("PB", "Z", "PM", "Z"), ("NB", "Z", "Z", "P"), ("N", "Z", "PS", "P"),
    ("Z", "Z", "PM", "PM"), ("P", "Z", "P", "PS"), ("PB", "Z", "PB", "Z"), ("NB", "P", "PM", "PM"),
    ("N", "P", "P", "P"), ("Z", "P", "P", "PS"), ("P", "P", "P", "PS"), ("PB", "P", "PB", "Z"),
    ("NB", "PB", "PM", "PM"), ("N", "PB", "P", "PS"), ("Z", "PB", "PB", "Z"), ("P", "PB", "PB", "Z"),
    ("PB", "PB", "PB", "Z"),
)


@dataclass(frozen=True)
class Universe:
    """A sampled universe of discourse: ``n_points`` evenly spaced on [lo, hi]."""
    lo: float = param(-0.01, doc="lower end, in the units of what it scales (normalised, 1)")
    hi: float = param(0.01, doc="upper end, in the units of what it scales (normalised, 1)")
    n_points: int = param(241, ge=3, le=100_001, doc="samples; n_points - 1 must be a multiple of (sets - 1)")

    def samples(self) -> np.ndarray:
        return np.linspace(self.lo, self.hi, self.n_points)

    def check(self, n_sets: int, what: str) -> None:
        if not self.hi > self.lo:
            raise ConfigError(f"{what}: universe hi = {self.hi} must exceed lo = {self.lo}")
        if (self.n_points - 1) % (n_sets - 1):
            raise ConfigError(f"{what}: n_points = {self.n_points} must be 1 + a multiple of "
                              f"{n_sets - 1} so that the {n_sets} set vertices lie on samples")


def triangle_vertices(universe: Universe, n_sets: int) -> np.ndarray:
    """(n_sets, 3) vertices [a, b, c] of evenly spaced triangles, shoulders at the ends."""
    x = universe.samples()
    step = (universe.n_points - 1) // (n_sets - 1)
    peaks = x[::step]
    a = np.concatenate([[peaks[0]], peaks[:-1]])
    c = np.concatenate([peaks[1:], [peaks[-1]]])
    return np.stack([a, peaks, c], axis=-1)


def _tri(x: np.ndarray, abc: np.ndarray) -> np.ndarray:
    """Membership of x (shape (...)) in each triangle of abc (T, 3): shape (..., T)."""
    a, b, c = abc[:, 0], abc[:, 1], abc[:, 2]
    x = x[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(b > a, (x - a) / np.where(b > a, b - a, 1.0), np.where(x >= a, 1.0, 0.0))
        down = np.where(c > b, (c - x) / np.where(c > b, c - b, 1.0), np.where(x <= c, 1.0, 0.0))
    return np.clip(np.minimum(up, down), 0.0, 1.0)


class FuzzySystem:
    """A Mamdani system with one or two inputs and one or more outputs, evaluated vectorised.

    Args:
        input_universes: one :class:`Universe` per input.
        input_sets: the set names of each input, in rising order.
        output_universes / output_sets: likewise for each output.
        rules: tuples (input labels..., output labels...), one per rule.
    """

    def __init__(self, input_universes, input_sets, output_universes, output_sets, rules):
        self.input_universes = tuple(input_universes)
        self.input_sets = tuple(tuple(s) for s in input_sets)
        self.output_universes = tuple(output_universes)
        self.output_sets = tuple(tuple(s) for s in output_sets)
        self.rules = tuple(tuple(r) for r in rules)
        n_in, n_out = len(self.input_sets), len(self.output_sets)
        if n_in not in (1, 2):
            raise ValueError("one or two inputs")
        for u, s in zip(self.input_universes + self.output_universes, self.input_sets + self.output_sets):
            u.check(len(s), "fuzzy universe")
            if len(s) > _MAX_SETS:
                raise ValueError(f"at most {_MAX_SETS} sets per variable, got {len(s)}")
        if len(self.output_sets) > 2:
            raise ValueError("at most two outputs")
        self._in_abc = [triangle_vertices(u, len(s)) for u, s in zip(self.input_universes, self.input_sets)]
        self._out_abc = [triangle_vertices(u, len(s)) for u, s in zip(self.output_universes, self.output_sets)]
        self._out_x = [u.samples() for u in self.output_universes]
        self._in_lo = np.array([u.lo for u in self.input_universes])
        self._in_hi = np.array([u.hi for u in self.input_universes])
        # rule -> antecedent set indices; per output, a mask (n_rules, n_out_sets)
        self._ante = np.array([[self.input_sets[i].index(r[i]) for i in range(n_in)] for r in self.rules])
        self._masks = []
        for o in range(n_out):
            mask = np.zeros((len(self.rules), len(self.output_sets[o])), dtype=bool)
            for k, r in enumerate(self.rules):
                mask[k, self.output_sets[o].index(r[n_in + o])] = True
            self._masks.append(mask)
        # tables for the compiled kernel.  Floats (2 + n_out, 4): rows 0-1 the inputs (lo, hi,
        # n_sets, 0), then the outputs (lo, hi, n_sets, samples between neighbouring peaks).
        # Integers (n_rules + n0 n1 + 1, 2 + n_out): first the rules, sorted by their antecedent
        # pair (s0, s1): antecedent set of each input, then consequent set of each output; then an
        # index, row n_rules + s0 n1 + s1 column 0 holding the first rule of pair (s0, s1) (the last
        # row: n_rules), so that the kernel visits only the rules of the <= 4 pairs an input fires.
        # One input is stored as two equal inputs (min(mu, mu) = mu).
        ins = [(u.lo, u.hi, len(s), 0.0) for u, s in zip(self.input_universes, self.input_sets)]
        outs = [(u.lo, u.hi, len(s), (u.n_points - 1) // (len(s) - 1))
                for u, s in zip(self.output_universes, self.output_sets)]
        self._k_f = np.array((ins * 2 if n_in == 1 else ins) + outs, dtype=float)
        ante = self._ante if n_in == 2 else np.repeat(self._ante, 2, axis=1)
        cons = np.array([[self.output_sets[o].index(r[n_in + o]) for o in range(n_out)]
                         for r in self.rules])
        rules = np.concatenate([ante, cons], axis=1)
        n0, n1 = len(self.input_sets[0]), len(self.input_sets[-1])
        rules = rules[np.lexsort((rules[:, 1], rules[:, 0]))]        # by pair; max is order-free
        pair = rules[:, 0] * n1 + rules[:, 1]
        index = np.zeros((n0 * n1 + 1, rules.shape[1]), dtype=np.int64)
        index[:, 0] = np.searchsorted(pair, np.arange(n0 * n1 + 1))
        self._k_i = np.ascontiguousarray(np.concatenate([rules, index]), dtype=np.int64)

    @property
    def n_inputs(self) -> int:
        return len(self.input_sets)

    def cuts(self, *inputs: np.ndarray) -> list[np.ndarray]:
        """Activation (cut level) of every output set: per output, shape (..., n_sets)."""
        if len(inputs) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} inputs, got {len(inputs)}")
        mus = []
        for i, x in enumerate(inputs):
            x = np.clip(np.asarray(x, dtype=float), self._in_lo[i], self._in_hi[i])
            mus.append(_tri(x, self._in_abc[i]))
        if self.n_inputs == 1:
            act = mus[0][..., self._ante[:, 0]]
        else:
            act = np.minimum(mus[0][..., self._ante[:, 0]], mus[1][..., self._ante[:, 1]])
        return [np.max(np.where(mask, act[..., None], 0.0), axis=-2) for mask in self._masks]

    def reference(self, *inputs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Crisp outputs (centroid) by the point-by-point numpy transcription (slow; an oracle)."""
        outs = []
        for o, cut in enumerate(self.cuts(*inputs)):
            outs.append(_centroid(self._out_x[o], self._out_abc[o], cut))
        return tuple(outs)

    def __call__(self, *inputs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Crisp outputs (centroid), each of the inputs' broadcast shape: through the piecewise
        form where the system has one (:attr:`pieces`), else the compiled kernel."""
        return self._evaluate(inputs, self.pieces is not None)

    def exact(self, *inputs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Crisp outputs through the compiled kernel (the piecewise form's oracle)."""
        return self._evaluate(inputs, False)

    def _evaluate(self, inputs, piecewise: bool) -> tuple[np.ndarray, ...]:
        if len(inputs) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} inputs, got {len(inputs)}")
        arrays = np.broadcast_arrays(*[np.asarray(x, dtype=float) for x in inputs])
        shape = arrays[0].shape
        x0 = np.ascontiguousarray(arrays[0]).reshape(-1)
        x1 = np.ascontiguousarray(arrays[-1]).reshape(-1)
        out = np.empty((x0.size, len(self.output_sets)))
        if piecewise and self.n_inputs == 1:
            _piecewise_kernel(x0, self.pieces, out)
        elif piecewise:
            _fis_pieces_kernel(x0, x1, self._k_f, self._k_i, self.pieces, out)
        else:
            self.evaluate_into(x0, x1, out)
        return tuple(out[:, o].reshape(shape) for o in range(out.shape[1]))

    @functools.cached_property
    def pieces(self) -> np.ndarray | None:
        """The piecewise rational form of a one-input, one-output system (:func:`piecewise_table`)
        or of a two-input one (:func:`piecewise_table2`), or None where it does not hold (then
        the kernel is used); built once per system."""
        if self.n_inputs == 1 and len(self.output_sets) == 1:
            return _pieces_of(self.input_universes[0], self.input_sets[0], self.output_universes[0],
                              self.output_sets[0], self.rules)
        if self.n_inputs == 2:
            return _pieces2_of(self.input_universes, self.input_sets, self.output_universes, self.output_sets,
                               self.rules)
        return None

    @property
    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """(floats, integers): the two arrays the compiled kernel reads (see ``__init__``).

        Pass them to :func:`eval_one` from compiled code.
        """
        return (self._k_f, self._k_i)

    def evaluate_into(self, x0: np.ndarray, x1: np.ndarray, out: np.ndarray) -> None:
        """The kernel on flat float64 inputs (N,) (x1 = x0 for one input); writes out (N, n_outputs).

        No allocation and no checks beyond numba's: the call for hot loops.
        """
        _fis_kernel(x0, x1, self._k_f, self._k_i, out)


def _centroid(x: np.ndarray, abc: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """Centroid of max_t min(cut_t, tri_t) as scikit-fuzzy integrates it (see module docstring)."""
    total, moment = _area_moment(x, abc, cut)
    return moment / np.fmax(total, np.finfo(float).eps)


def _area_moment(x: np.ndarray, abc: np.ndarray, cut: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area and first moment of the interpolant of max_t min(cut_t, tri_t) (:func:`_centroid`)."""
    shape = cut.shape[:-1]
    a, b, c = abc[:, 0], abc[:, 1], abc[:, 2]
    left = a + cut * (b - a)
    right = c - cut * (c - b)
    pts = np.concatenate([np.broadcast_to(x, shape + x.shape), left, right], axis=-1)
    pts.sort(axis=-1)
    mf = np.max(np.minimum(cut[..., None, :], _tri(pts, abc)), axis=-1)
    x1, x2 = pts[..., :-1], pts[..., 1:]
    y1, y2 = mf[..., :-1], mf[..., 1:]
    h = x2 - x1
    area = 0.5 * h * (y1 + y2)
    moment = x1 * area + h * h * (y1 + 2.0 * y2) / 6.0
    return area.sum(axis=-1), moment.sum(axis=-1)


# --- the compiled kernel ----------------------------------------------------------------------



@numba.njit(cache=True, nogil=True, inline="always")
def _memberships(x, lo, hi, n_sets, mu):
    """Memberships of x in n_sets evenly spaced triangles on [lo, hi] (x clipped), into mu; returns
    i, the lower of the two neighbouring sets x is in (every other membership is 0)."""
    for t in range(n_sets):
        mu[t] = 0.0
    if x < lo:
        x = lo
    elif x > hi:
        x = hi
    r = (x - lo) / (hi - lo) * (n_sets - 1)
    i = int(np.floor(r))
    if i >= n_sets - 1:
        i = n_sets - 2
    if i < 0:                                         # x not a number: stay inside mu
        i = 0
    frac = r - i
    mu[i] = 1.0 - frac
    mu[i + 1] = frac
    return i


@numba.njit(cache=True, nogil=True, inline="always")
def _f(u, ci, cj):
    """The aggregate between neighbouring peaks: max(min(ci, 1 - u), min(cj, u))."""
    a = 1.0 - u
    if ci < a:
        a = ci
    b = u
    if cj < b:
        b = cj
    return a if a > b else b


@numba.njit(cache=True, nogil=True)
def _centroid_fast(cut, n_sets, lo, hi, step, q):
    """Centroid of the clipped, max-aggregated triangles (cut (n_sets,)), as scikit-fuzzy has it."""
    area, moment = _area_moment_fast(cut, n_sets, lo, hi, step, q)
    if area < 2.220446049250313e-16:
        area = 2.220446049250313e-16
    return moment / area


@numba.njit(cache=True, nogil=True, inline="always")
def _area_moment_fast(cut, n_sets, lo, hi, step, q):
    """Area and first moment of the interpolant :func:`_centroid_fast` divides (no floor on the area)."""
    w = (hi - lo) / (n_sets - 1)                     # distance between neighbouring peaks
    area = 0.0
    moment = 0.0
    for i in range(n_sets - 1):
        ci = cut[i]
        cj = cut[i + 1]
        if ci <= 0.0 and cj <= 0.0:
            continue
        # the points between which the interpolant through scikit-fuzzy's points is linear
        q[0] = 0.0
        if ci <= 0.0:                                # f = min(cj, u): one kink, at cut point cj
            q[1] = cj
            q[2] = 1.0
            m = 3
        elif cj <= 0.0:                              # f = min(ci, 1 - u): one kink, at 1 - ci
            q[1] = 1.0 - ci
            q[2] = 1.0
            m = 3
        else:
            # f = max(A, B), A = min(ci, 1 - u) falling, B = min(cj, u) rising: they cross once,
            # at u*; left of it f = A (kink at the cut point 1 - ci), right of it f = B (kink at
            # the cut point cj).  u* itself is generally not one of scikit-fuzzy's points, so
            # there the interpolant is the chord between its neighbouring points pl <= u* <= pr.
            if ci <= cj and ci <= 0.5:
                us = ci                              # A's plateau meets B's rising edge
            elif ci >= 0.5 and cj >= 0.5:
                us = 0.5                             # the two edges meet
            else:
                us = 1.0 - cj                        # A's falling edge meets B's plateau
            fl = np.floor(us * step)
            pl = fl / step
            pr = min(fl + 1.0, step) / step
            a_cut = 1.0 - ci
            b_cut = cj
            lo1 = lo2 = hi1 = hi2 = -1.0             # the cut points below / above u*, in order
            for c in (a_cut, b_cut):
                if c <= us:
                    if c > pl:
                        pl = c
                    if lo1 < 0.0:
                        lo1 = c
                    elif c < lo1:
                        lo2 = lo1
                        lo1 = c
                    else:
                        lo2 = c
                else:
                    if c < pr:
                        pr = c
                    if hi1 < 0.0:
                        hi1 = c
                    elif c < hi1:
                        hi2 = hi1
                        hi1 = c
                    else:
                        hi2 = c
            m = 1
            for c in (lo1, lo2):
                if c >= 0.0:
                    q[m] = c
                    m += 1
            q[m] = pl
            q[m + 1] = pr
            m += 2
            for c in (hi1, hi2):
                if c >= 0.0:
                    q[m] = c
                    m += 1
            q[m] = 1.0
            m += 1
        a_u = 0.0
        m_u = 0.0
        u1 = q[0]
        y1 = _f(u1, ci, cj)
        for a in range(1, m):
            u2 = q[a]
            y2 = _f(u2, ci, cj)
            h = u2 - u1
            if h > 0.0:
                seg = 0.5 * h * (y1 + y2)
                a_u += seg
                m_u += u1 * seg + h * h * (y1 + 2.0 * y2) / 6.0
            u1 = u2
            y1 = y2
        p_i = lo + i * w
        area += w * a_u
        moment += w * (p_i * a_u + w * m_u)
    return area, moment


_MAX_SETS = 16


@numba.njit(cache=True, nogil=True)
def eval_one(x0, x1, kf, ki, mu0, mu1, cut, q, out, row):
    """One evaluation (inputs x0, x1; x1 = x0 for one input) into out[row, :n_outputs]."""
    _cuts(x0, x1, kf, ki, mu0, mu1, cut)
    for o in range(kf.shape[0] - 2):
        out[row, o] = _centroid_fast(cut[o], int(kf[2 + o, 2]), kf[2 + o, 0], kf[2 + o, 1],
                                     kf[2 + o, 3], q)


@numba.njit(cache=True, nogil=True, inline="always")
def _cuts(x0, x1, kf, ki, mu0, mu1, cut):
    """Every output set's cut (activation) at inputs (x0, x1), into cut (n_outputs, sets).

    Only the rules of the (at most four) antecedent pairs the inputs fire are visited, through the
    index of the integer table; every other rule's activation is 0 and changes no cut."""
    n0, n1 = int(kf[0, 2]), int(kf[1, 2])
    i0 = _memberships(x0, kf[0, 0], kf[0, 1], n0, mu0)
    i1 = _memberships(x1, kf[1, 0], kf[1, 1], n1, mu1)
    n_out = kf.shape[0] - 2
    for o in range(n_out):
        for t in range(int(kf[2 + o, 2])):
            cut[o, t] = 0.0
    first = ki.shape[0] - n0 * n1 - 1                 # the index's first row
    for s0 in range(i0, i0 + 2):
        for s1 in range(i1, i1 + 2):
            p = first + s0 * n1 + s1
            for r in range(ki[p, 0], ki[p + 1, 0]):
                act = min(mu0[s0], mu1[s1])
                if act > 0.0:
                    for o in range(n_out):
                        c = ki[r, 2 + o]
                        if act > cut[o, c]:
                            cut[o, c] = act


@numba.njit(cache=True, nogil=True)
def _fis_kernel(x0, x1, kf, ki, out):
    mu0, mu1, cut, q, _ = scratch_arrays()
    for n in range(x0.shape[0]):
        eval_one(x0[n], x1[n], kf, ki, mu0, mu1, cut, q, out, n)


@numba.njit(cache=True, nogil=True)
def scratch_arrays():
    """Work arrays of :func:`eval_one`: memberships (2x), cuts, points, one output row."""
    return (np.empty(16), np.empty(16), np.empty((2, 16)), np.empty(16), np.empty((1, 2)))



# --- the piecewise rational form of a one-input system ------------------------------------------

#: the largest difference allowed between the piecewise form and the compiled kernel, relative to
#: the output universe's half-width (checked at every build, at random inputs, each piece's ends
#: and middle, the universe's edges and beyond them); a system that misses it keeps the kernel
PIECEWISE_TOLERANCE = 1e-13

#: fitting nodes per piece, in the piece's own coordinate t in [0, 1] (Chebyshev points: the fit of
#: a cubic through them is well conditioned; more than 4 average the rounding of the exact values)
_NODES = 0.5 - 0.5 * np.cos((2 * np.arange(8) + 1) * np.pi / 16)


@functools.lru_cache(maxsize=16)
def _pieces_of(u_in: Universe, sets_in: tuple, u_out: Universe, sets_out: tuple, rules: tuple) -> np.ndarray | None:
    return piecewise_table(FuzzySystem([u_in], [sets_in], [u_out], [sets_out], rules))


def piecewise_table(system: FuzzySystem) -> np.ndarray | None:
    """The one-input ``system``'s output as a cubic over a quadratic on each piece of a uniform
    grid of its input universe (see the module docstring), or None if it does not reproduce the
    compiled kernel within :data:`PIECEWISE_TOLERANCE`.

    Returns a (1 + P, 7) table: row 0 (lo, hi, P, 0, 0, 0, 0); row 1 + k the moment's and the
    area's coefficients (m0, m1, m2, m3, a0, a1, a2) in t = the input's position within piece k
    (0 at its lower end, 1 at its upper one); the output is m(t) / a(t).

    The fit (0.24 s) is kept in the kernels' cache folder (:func:`afismc.jit.cache_root`), named by
    the system and this module's source; a table read from there is checked like a new one, and
    fitted again if it misses."""
    return _cached_fit(system, 7, lambda t: _reproduces(system, t), lambda: _fit(system),
                       lambda t: _reproduces(system, t))


def _cached_fit(system: FuzzySystem, columns: int, check_read, fit, check_new) -> np.ndarray | None:
    """A system's piecewise table: read from the cache folder if ``check_read`` accepts it, else
    ``fit()`` (None: no table) kept there if ``check_new`` accepts it (else None); read-only."""
    cached = _cache_file(system)
    table = _read_table(cached, columns)
    if table is not None and check_read(table):
        table.setflags(write=False)
        return table
    table = fit()
    if table is None or not check_new(table):
        return None
    try:
        with atomic(cached) as tmp, open(tmp, "wb") as f:
            np.save(f, table, allow_pickle=False)
    except OutputError:                      # a cache that cannot be written: fitted each time
        pass
    table.setflags(write=False)
    return table


def _fit(system: FuzzySystem) -> np.ndarray:
    u_in, u_out = system.input_universes[0], system.output_universes[0]
    n_in, n_out = len(system.input_sets[0]), len(system.output_sets[0])
    per_interval = (u_out.n_points - 1) // (n_out - 1)      # the output's samples between two peaks
    n_pieces = (n_in - 1) * per_interval
    width, starts = _piece_starts(u_in, n_pieces)
    x = starts[:, None] + width * _NODES[None, :]            # (P, nodes)
    area, moment = _area_moment(system._out_x[0], system._out_abc[0], system.cuts(x)[0])
    vm = np.vander(_NODES, 4, increasing=True)
    table = np.zeros((1 + n_pieces, 7))
    table[0, :3] = u_in.lo, u_in.hi, n_pieces
    table[1:, :4] = np.linalg.lstsq(vm, moment.T, rcond=None)[0].T
    table[1:, 4:] = np.linalg.lstsq(vm[:, :3], area.T, rcond=None)[0].T
    return table


def _piece_starts(u_in: Universe, n_pieces: int) -> tuple[float, np.ndarray]:
    """The pieces' common width and their lower ends on the input universe (a uniform grid)."""
    width = (u_in.hi - u_in.lo) / n_pieces
    return width, u_in.lo + width * np.arange(n_pieces)


def _reproduces(system: FuzzySystem, table: np.ndarray) -> bool:
    """Whether ``table`` gives the compiled kernel's output within :data:`PIECEWISE_TOLERANCE` at
    random inputs, each piece's ends and middle, the universe's edges and beyond them."""
    u_in, u_out = system.input_universes[0], system.output_universes[0]
    n_pieces = int(table[0, 2])
    if table.shape[0] != 1 + n_pieces or table[0, 0] != u_in.lo or table[0, 1] != u_in.hi:
        return False
    width, starts = _piece_starts(u_in, n_pieces)
    span = u_in.hi - u_in.lo
    rng = np.random.default_rng(0)
    probe = np.concatenate([rng.uniform(u_in.lo - 0.1 * span, u_in.hi + 0.1 * span, 4000),
                            starts, starts + 0.5 * width, np.nextafter(starts, -np.inf), [u_in.hi, u_in.hi * 2]])
    got = np.empty((probe.size, 1))
    _piecewise_kernel(probe, table, got)
    want = np.empty((probe.size, 1))
    system.evaluate_into(probe, probe, want)
    return bool(np.all(np.abs(got - want) <= PIECEWISE_TOLERANCE * 0.5 * (u_out.hi - u_out.lo)))


def _cache_file(system: FuzzySystem) -> Path:
    what = repr((system.input_universes, system.input_sets, system.output_universes, system.output_sets,
                 system.rules, _NODES.tolist(), module_digest(Path(__file__))))
    return cache_root() / f"fis-pieces-{hashlib.sha256(what.encode()).hexdigest()[:24]}.npy"


def _read_table(path: Path, columns: int) -> np.ndarray | None:
    try:
        table = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    ok = isinstance(table, np.ndarray) and table.dtype == np.float64 and table.ndim == 2 and table.shape[1] == columns
    return table if ok and table.shape[0] > 1 else None


@numba.njit(cache=True, nogil=True, inline="always")
def eval_piecewise(x, table):
    """A one-input system's output at ``x`` from its :func:`piecewise_table` (x clipped to the
    universe; a NaN input gives 0, as the kernel does: no set fires)."""
    if not (x == x):
        return 0.0
    k, t = _piece_coordinate(x, table[0, 0], table[0, 1], table[0, 2])
    c = table[1 + k]
    return (c[0] + t * (c[1] + t * (c[2] + t * c[3]))) / (c[4] + t * (c[5] + t * c[6]))


@numba.njit(cache=True, nogil=True)
def _piecewise_kernel(x, table, out):
    for n in range(x.shape[0]):
        out[n, 0] = eval_piecewise(x[n], table)


# --- the piecewise rational form of a two-input system -------------------------------------------

#: coefficients per output and piece of a two-input system's table: the moment's cubic in (s, t)
#: (1, s, s^2, s^3, t, st, s^2 t, t^2, s t^2, t^3), then the area's quadratic (1, s, s^2, t, st, t^2)
_COEFFS2 = 16


def _monomials(s: np.ndarray, t: np.ndarray, degree: int) -> np.ndarray:
    """(..., k) the monomials s^i t^j, i + j <= degree, in :data:`_COEFFS2`'s order (by t's power)."""
    return np.stack([s ** i * t ** j for j in range(degree + 1) for i in range(degree + 1 - j)], axis=-1)


def _triangle_nodes(vertices) -> np.ndarray:
    """(15, 2) the interior points of the degree-7 barycentric lattice of a triangle in (s, t)."""
    v = np.asarray(vertices, dtype=float)
    lam = np.array([(i, j, 7 - i - j) for i in range(1, 7) for j in range(1, 7 - i)], dtype=float) / 7.0
    return lam @ v


#: fitting nodes in (s, t) of the five kinds of piece: the whole square, the two halves of a square
#: the main diagonal cuts (s <= t, s > t) and the two its anti-diagonal cuts (s + t <= 1, s + t > 1)
_NODES2 = (np.stack(np.meshgrid(_NODES[::2], _NODES[::2], indexing="ij"), axis=-1).reshape(-1, 2),
           _triangle_nodes([(0, 0), (0, 1), (1, 1)]), _triangle_nodes([(0, 0), (1, 0), (1, 1)]),
           _triangle_nodes([(0, 0), (1, 0), (0, 1)]), _triangle_nodes([(1, 0), (0, 1), (1, 1)]))


def _grid_per_cell(system: FuzzySystem) -> int | None:
    """Pieces per input interval and axis of a two-input system: where the aggregate's kinks cross
    the outputs' samples (the common multiple of their samples between peaks), made even so that the
    interval's middle is a piece boundary; None above 240 (the table would outgrow its use)."""
    steps = [(u.n_points - 1) // (len(sets) - 1) for u, sets in zip(system.output_universes, system.output_sets)]
    g = int(np.lcm.reduce(steps))
    g *= 1 + g % 2
    return g if g <= 240 else None


@functools.lru_cache(maxsize=16)
def _pieces2_of(u_in: tuple, sets_in: tuple, u_out: tuple, sets_out: tuple, rules: tuple) -> np.ndarray | None:
    return piecewise_table2(FuzzySystem(u_in, sets_in, u_out, sets_out, rules))


def piecewise_table2(system: FuzzySystem) -> np.ndarray | None:
    """A two-input ``system``'s outputs as a cubic over a quadratic in the input's position on each
    piece (see the module docstring), or None if that form does not reproduce the compiled kernel
    within :data:`PIECEWISE_TOLERANCE` (or its grid would be too fine).

    Between neighbouring peaks of the two inputs (an input cell, with memberships 1 - a, a and
    1 - b, b) every rule's activation is one of a, 1 - a, b, 1 - b, and which one changes only on
    the lines a = b, a + b = 1, a = 1/2 and b = 1/2; the aggregate's kinks cross the outputs'
    samples on the lines a, b = k / G.  So the cell is cut into G x G squares, those on the two
    diagonals halved, and on each piece every output's area is a quadratic and its first moment a
    cubic in the square's own coordinates (s, t) in [0, 1]^2, fitted from the compiled kernel's
    exact area and moment at the piece's nodes (:data:`_NODES2`).

    Returns a table (1 + P0 P1 + C 2G, n_outputs 16): row 0 (lo0, hi0, P0, lo1, hi1, P1, G, C),
    P the pieces along an input, C the input cells; row 1 + k0 P1 + k1 square (k0, k1)'s
    coefficients (:data:`_COEFFS2` per output), its part s <= t or s + t <= 1 where a diagonal
    halves it; the other halves after them, 2G a cell (the main diagonal's, then the other's).
    Kept in the cache folder like :func:`piecewise_table`'s."""
    g = _grid_per_cell(system)
    return _cached_fit(system, _COEFFS2 * len(system.output_sets), lambda t: _reproduces2(system, t, thorough=False),
                       lambda: None if g is None else _fit2(system, g), lambda t: _reproduces2(system, t))


def _fit2(system: FuzzySystem, g: int) -> np.ndarray:
    (u0, u1), n_out = system.input_universes, len(system.output_sets)
    c0, c1 = len(system.input_sets[0]) - 1, len(system.input_sets[1]) - 1
    p0, p1 = c0 * g, c1 * g
    k0, k1 = (k.reshape(-1) for k in np.meshgrid(np.arange(p0), np.arange(p1), indexing="ij"))
    kx, ky = k0 % g, k1 % g
    kind = np.where(kx == ky, 1, np.where(kx + ky == g - 1, 3, 0))             # the first part's kind
    table = np.zeros((1 + p0 * p1 + c0 * c1 * 2 * g, n_out * _COEFFS2))
    table[0, :8] = u0.lo, u0.hi, p0, u1.lo, u1.hi, p1, g, c0 * c1
    split = np.flatnonzero(kind > 0)
    cell = (k0[split] // g) * c1 + k1[split] // g
    second = 1 + p0 * p1 + cell * 2 * g + np.where(kind[split] == 1, kx[split], g + kx[split])
    jobs = [(kind, np.arange(k0.size), 1 + np.arange(k0.size)),           # (node kinds, squares, rows)
            (kind[split] + 1, split, second)]
    kf, ki = system.tables
    for kinds, squares, rows in jobs:
        for kd in np.unique(kinds):
            sel = kinds == kd
            sq, rw, nodes = squares[sel], rows[sel], _NODES2[kd]
            x0 = u0.lo + (k0[sq, None] + nodes[None, :, 0]) * ((u0.hi - u0.lo) / p0)
            x1 = u1.lo + (k1[sq, None] + nodes[None, :, 1]) * ((u1.hi - u1.lo) / p1)
            am = np.empty((x0.size, n_out, 2))
            _area_moment_kernel(x0.reshape(-1), x1.reshape(-1), kf, ki, am)
            am = am.reshape(sq.size, nodes.shape[0], n_out, 2)
            pm = np.linalg.pinv(_monomials(nodes[:, 0] - 0.5, nodes[:, 1] - 0.5, 3))  # (10, nodes)
            pa = np.linalg.pinv(_monomials(nodes[:, 0] - 0.5, nodes[:, 1] - 0.5, 2))  # (6, nodes)
            for o in range(n_out):
                table[rw, o * _COEFFS2:o * _COEFFS2 + 10] = am[:, :, o, 1] @ pm.T
                table[rw, o * _COEFFS2 + 10:(o + 1) * _COEFFS2] = am[:, :, o, 0] @ pa.T
    return table


def _reproduces2(system: FuzzySystem, table: np.ndarray, thorough: bool = True) -> bool:
    """Whether a two-input ``table`` gives the compiled kernel's outputs within
    :data:`PIECEWISE_TOLERANCE` at a random point of every piece, random inputs and the universe's
    edges and beyond them; ``thorough`` (a new fit) also at every piece's corners, the middles of
    its edges and points on both sides of its boundaries (0.19 s against 0.02 s)."""
    (u0, u1), n_out = system.input_universes, len(system.output_sets)
    c0, c1 = len(system.input_sets[0]) - 1, len(system.input_sets[1]) - 1
    g = int(table[0, 6])
    p0, p1 = c0 * g, c1 * g
    if (g < 2 or table.shape != (1 + p0 * p1 + c0 * c1 * 2 * g, n_out * _COEFFS2)
            or tuple(table[0, :8]) != (u0.lo, u0.hi, p0, u1.lo, u1.hi, p1, g, c0 * c1)):
        return False
    rng = np.random.default_rng(0)
    k0, k1 = (k.reshape(-1) for k in np.meshgrid(np.arange(p0), np.arange(p1), indexing="ij"))
    st = rng.uniform(0.0, 1.0, (k0.size, 2))
    lo_, hi_ = st.min(axis=1), st.max(axis=1)
    on_main = k0 % g == k1 % g
    on_anti = (k0 % g + k1 % g == g - 1) & ~on_main
    flip = st.sum(axis=1) > 1.0
    # a point in each square's first part (s <= t on the main diagonal, s + t <= 1 on the other) ...
    first = np.where(on_main[:, None], np.stack([lo_, hi_], axis=1),
                     np.where((on_anti & flip)[:, None], 1.0 - st, st))
    # ... and in the second part of each square a diagonal halves
    second = np.where(on_main[:, None], np.stack([hi_, lo_], axis=1), np.where(flip[:, None], st, 1.0 - st))
    split = on_main | on_anti
    a0 = np.concatenate([(k0 + first[:, 0]) / p0, (k0[split] + second[split, 0]) / p0])
    a1 = np.concatenate([(k1 + first[:, 1]) / p1, (k1[split] + second[split, 1]) / p1])
    edges = np.array([-0.5, -1e-9, 0.0, 1.0, 1.0 + 1e-9, 2.0])
    e0, e1 = np.meshgrid(np.concatenate([edges, rng.uniform(-0.1, 1.1, 10)]),
                         np.concatenate([edges, rng.uniform(-0.1, 1.1, 10)]), indexing="ij")
    rand = rng.uniform(-0.1, 1.1, (2, 4000))
    xs0, xs1 = [a0, e0.reshape(-1), rand[0]], [a1, e1.reshape(-1), rand[1]]
    if thorough:
        r0, r1 = np.arange(p0 + 1) / p0, np.arange(p1 + 1) / p1
        g0, g1 = np.meshgrid(np.concatenate([r0, r0[:-1] + 0.5 / p0, np.nextafter(r0, -np.inf)]),
                             np.concatenate([r1, r1[:-1] + 0.5 / p1, np.nextafter(r1, np.inf)]), indexing="ij")
        rand = rng.uniform(-0.1, 1.1, (2, 20000))
        xs0 += [g0.reshape(-1), rand[0]]
        xs1 += [g1.reshape(-1), rand[1]]
    x0 = u0.lo + np.concatenate(xs0) * (u0.hi - u0.lo)
    x1 = u1.lo + np.concatenate(xs1) * (u1.hi - u1.lo)
    got, want = np.empty((x0.size, n_out)), np.empty((x0.size, n_out))
    _piecewise2_kernel(x0, x1, table, got)
    system.evaluate_into(x0, x1, want)
    half = np.array([0.5 * (u.hi - u.lo) for u in system.output_universes])
    return bool(np.all(np.abs(got - want) <= PIECEWISE_TOLERANCE * half))


@numba.njit(cache=True, nogil=True)
def _area_moment_kernel(x0, x1, kf, ki, out):
    """Every output's area and first moment (out (N, n_outputs, 2)) at inputs (x0, x1) (N,)."""
    mu0, mu1, cut, q, _ = scratch_arrays()
    for n in range(x0.shape[0]):
        _cuts(x0[n], x1[n], kf, ki, mu0, mu1, cut)
        for o in range(kf.shape[0] - 2):
            a, m = _area_moment_fast(cut[o], int(kf[2 + o, 2]), kf[2 + o, 0], kf[2 + o, 1], kf[2 + o, 3], q)
            out[n, o, 0] = a
            out[n, o, 1] = m


@numba.njit(cache=True, nogil=True, inline="always")
def _piece_coordinate(x, lo, hi, n):
    """(k, s): x's piece along an input of n pieces on [lo, hi] (x clipped) and its place in it."""
    if x < lo:
        x = lo
    elif x > hi:
        x = hi
    r = (x - lo) / (hi - lo) * n
    k = int(np.floor(r))
    if k > n - 1:
        k = int(n) - 1
    return k, r - k


@numba.njit(cache=True, nogil=True, inline="always")
def eval_piecewise2(x0, x1, table, out, row):
    """A two-input system's outputs at (x0, x1) from its :func:`piecewise_table2`, into
    out[row, :n_outputs] (inputs clipped to the universes; not for NaN inputs)."""
    h = table[0]
    p1 = int(h[5])
    g = int(h[6])
    k0, s = _piece_coordinate(x0, h[0], h[1], h[2])
    k1, t = _piece_coordinate(x1, h[3], h[4], h[5])
    kx = k0 % g
    ky = k1 % g
    k = 1 + k0 * p1 + k1
    if kx == ky:
        if s > t:
            k = 1 + int(h[2]) * p1 + ((k0 // g) * (p1 // g) + k1 // g) * 2 * g + kx
    elif kx + ky == g - 1:
        if s + t > 1.0:
            k = 1 + int(h[2]) * p1 + ((k0 // g) * (p1 // g) + k1 // g) * 2 * g + g + kx
    c = table[k]
    s -= 0.5
    t -= 0.5
    for o in range(out.shape[1]):
        b = o * _COEFFS2
        m = (c[b] + s * (c[b + 1] + s * (c[b + 2] + s * c[b + 3]))
             + t * (c[b + 4] + s * (c[b + 5] + s * c[b + 6]) + t * (c[b + 7] + s * c[b + 8] + t * c[b + 9])))
        a = c[b + 10] + s * (c[b + 11] + s * c[b + 12]) + t * (c[b + 13] + s * c[b + 14] + t * c[b + 15])
        out[row, o] = m / a


@numba.njit(cache=True, nogil=True)
def _piecewise2_kernel(x0, x1, table, out):
    for n in range(x0.shape[0]):
        eval_piecewise2(x0[n], x1[n], table, out, n)


#: the pieces of a two-input system that has none (:func:`eval_fis` then calls the kernel)
NO_PIECES2 = np.zeros((1, 2 * _COEFFS2))
NO_PIECES2.setflags(write=False)


def pieces_for_law(system: FuzzySystem | None) -> np.ndarray:
    """What a compiled law passes :func:`eval_fis` as a two-input system's pieces: its table, or
    :data:`NO_PIECES2` where it has none or there is no system (then the kernel runs)."""
    pieces = system.pieces if system is not None else None
    return pieces if pieces is not None else NO_PIECES2


@numba.njit(cache=True, nogil=True, inline="always")
def eval_fis(x0, x1, kf, ki, pieces, mu0, mu1, cut, q, out, row):
    """A two-input system's outputs at (x0, x1) into out[row, :n_outputs]: through its
    :func:`piecewise_table2` (``pieces``), or the kernel (:func:`eval_one`, with its work arrays)
    where it has none (:data:`NO_PIECES2`) or an input is not a number (as the kernel has it)."""
    if pieces.shape[0] > 1 and x0 == x0 and x1 == x1:
        eval_piecewise2(x0, x1, pieces, out, row)
    else:
        eval_one(x0, x1, kf, ki, mu0, mu1, cut, q, out, row)


def nan_outputs_zero(x0: np.ndarray, x1: np.ndarray, outputs: tuple) -> tuple:
    """The outputs of a two-input system (arrays, one per output) with 0 where an input is not a
    number, as where no rule fires: the rule of the compiled ISMC law's FIS-2
    (:func:`afismc.controllers.ismc.ismc_law`), for its numpy form."""
    bad = ~((x0 == x0) & (x1 == x1))
    if not np.any(bad):
        return outputs
    return tuple(np.where(bad, 0.0, y) for y in outputs)


@numba.njit(cache=True, nogil=True)
def _fis_pieces_kernel(x0, x1, kf, ki, pieces, out):
    mu0, mu1, cut, q, _ = scratch_arrays()
    for n in range(x0.shape[0]):
        eval_fis(x0[n], x1[n], kf, ki, pieces, mu0, mu1, cut, q, out, n)


# --- the thesis's two systems ------------------------------------------------------------------

def fis1(input_universe: Universe = Universe(), output_universe: Universe = Universe()) -> FuzzySystem:
    """FIS-1 (Table 3.3): s -> switching output, 7 sets each."""
    rules = [(k, v) for k, v in FIS1_RULES.items()]
    return FuzzySystem([input_universe], [FIS1_INPUT_SETS], [output_universe], [FIS1_OUTPUT_SETS], rules)


def fis2_rules() -> list[tuple[str, str, str, str]]:
    """The 25 rules of Tables 3.4/3.5 as (e, de, kp, ki)."""
    return [(e, de, KP_TABLE[de][e], KI_TABLE[de][e]) for de in FIS2_INPUT_SETS for e in FIS2_INPUT_SETS]


def fis2(e_universe: Universe = Universe(), de_universe: Universe = Universe(),
         kp_universe: Universe = Universe(), ki_universe: Universe = Universe()) -> FuzzySystem:
    """FIS-2 (Tables 3.4, 3.5): (e, de) -> (Kp, Ki), 5 sets each, 25 rules."""
    return FuzzySystem([e_universe, de_universe], [FIS2_INPUT_SETS, FIS2_INPUT_SETS],
                       [kp_universe, ki_universe], [FIS2_OUTPUT_SETS, FIS2_OUTPUT_SETS], fis2_rules())


def to_skfuzzy(system: FuzzySystem):
    """The same system as a scikit-fuzzy ``ControlSystem`` (the reference implementation).

    Returns (control_system, input_labels, output_labels).
    """
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    ins, outs = [], []
    for i, (u, sets) in enumerate(zip(system.input_universes, system.input_sets)):
        var = ctrl.Antecedent(u.samples(), f"in{i}")
        for name, abc in zip(sets, triangle_vertices(u, len(sets))):
            var[name] = fuzz.trimf(var.universe, abc)
        ins.append(var)
    for o, (u, sets) in enumerate(zip(system.output_universes, system.output_sets)):
        var = ctrl.Consequent(u.samples(), f"out{o}", defuzzify_method="centroid")
        for name, abc in zip(sets, triangle_vertices(u, len(sets))):
            var[name] = fuzz.trimf(var.universe, abc)
        outs.append(var)
    rules = []
    n_in = system.n_inputs
    for r in system.rules:
        ante = ins[0][r[0]]
        for i in range(1, n_in):
            ante = ante & ins[i][r[i]]
        cons = [outs[o][r[n_in + o]] for o in range(len(outs))]
        rules.append(ctrl.Rule(ante, cons if len(cons) > 1 else cons[0]))
    return ctrl.ControlSystem(rules), [v.label for v in ins], [v.label for v in outs]
