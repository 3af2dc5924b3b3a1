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
points where each clipped set meets its cut, and integrates the piecewise-linear aggregate exactly
between those points.  We do the same with a fixed number of points per evaluation (the
universe samples plus two cut points per output set, sorted), so any batch shape is one
vectorised call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ConfigError, param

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
    lo: float = -0.01
    hi: float = 0.01
    n_points: int = param(241, ge=3, doc="samples; n_points - 1 must be a multiple of (sets - 1)")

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

    def __call__(self, *inputs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Crisp outputs (centroid), each of the inputs' broadcast shape."""
        outs = []
        for o, cut in enumerate(self.cuts(*inputs)):
            outs.append(_centroid(self._out_x[o], self._out_abc[o], cut))
        return tuple(outs)


def _centroid(x: np.ndarray, abc: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """Centroid of max_t min(cut_t, tri_t) as scikit-fuzzy integrates it (see module docstring)."""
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
    total = area.sum(axis=-1)
    return moment.sum(axis=-1) / np.fmax(total, np.finfo(float).eps)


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
