"""Wins, ties and losses with their statistics: the one rule every verdict of a study states.

A verdict compares a subject (AFISMC) with a baseline (ISMC, or an equal-effort variant of it)
cell by cell on one error measure (RMS, rad), lower is better:

* a cell is a **tie** when both errors are below the *resolution floor* (``floor``, rad: a
  hold residue far below any encoder's resolution says nothing about the laws) or when they are
  within the *tie band* of each other (|subject - baseline| <= ``band`` x the larger); else a **win** (subject lower)
  or a **loss**;
* the **sign test**: the exact two-sided binomial test of wins against losses, ties dropped
  (:func:`scipy.stats.binomtest`), under the null that either is equally likely;
* the **geometric-mean ratio** subject / baseline of the floored errors (max(x, floor): two
  errors below the floor are a ratio of 1), with a 95 % percentile **bootstrap interval** that
  resamples whole *groups* (references): cells of one reference share its trajectory and are not
  independent draws.  The resampling is written here rather than taken from
  :func:`scipy.stats.bootstrap`, which resamples observations, not clusters of them; its
  generator is seeded, so the interval is the same on every run.

:func:`compare` returns the verdict as a plain dict (it goes to JSON); :func:`sentence` says it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: the declared tie band: within 1 % of each other is a tie, 1
TIE_BAND = 0.01
#: the declared resolution floor, rad RMS: a third of a 16-bit encoder's quantization noise
#: (2 pi / 65536 / sqrt(12) = 2.8e-5 rad); both errors below it is a tie
RESOLUTION_FLOOR_RAD = 1e-5
#: bootstrap replicates and the generator's seed (fixed: the same interval on every run)
N_BOOTSTRAP = 4000
BOOTSTRAP_SEED = 2019


def outcome(subject: float, baseline: float, band: float = TIE_BAND, floor: float = RESOLUTION_FLOOR_RAD) -> str:
    """``"win"``, ``"tie"`` or ``"loss"`` of one cell (lower is better; see the module docstring)."""
    if not (math.isfinite(subject) and math.isfinite(baseline)) or subject < 0 or baseline < 0:
        raise ValueError(f"errors must be finite and >= 0, got {subject!r} and {baseline!r}")
    if max(subject, baseline) < floor:
        return "tie"
    if abs(subject - baseline) <= band * max(subject, baseline):
        return "tie"
    return "win" if subject < baseline else "loss"


def sign_test_p(wins: int, losses: int) -> float:
    """Two-sided exact binomial p-value of ``wins`` against ``losses`` (1 when both are 0)."""
    if wins + losses == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(wins, wins + losses, 0.5).pvalue)


def compare(subject: Sequence[float], baseline: Sequence[float], groups: Sequence[str],
            band: float = TIE_BAND, floor: float = RESOLUTION_FLOOR_RAD, confidence: float = 0.95,
            n_bootstrap: int = N_BOOTSTRAP, seed: int = BOOTSTRAP_SEED) -> dict:
    """The verdict over paired cells: ``subject[i]`` and ``baseline[i]`` are one cell's errors
    (rad), ``groups[i]`` its reference (what the bootstrap resamples whole).

    Returns ``n``, ``wins``, ``ties``, ``losses``, ``tie_band``, ``resolution_floor_rad``,
    ``sign_test_p``, ``geomean_ratio``, ``ci`` ([lo, hi], None with fewer than 2 groups),
    ``confidence``, ``groups`` (how many) and ``outcomes`` (per cell)."""
    s, b = np.asarray(subject, dtype=float), np.asarray(baseline, dtype=float)
    if s.shape != b.shape or s.ndim != 1 or len(groups) != len(s):
        raise ValueError(f"subject, baseline and groups must be 1-D of one length, got {s.shape}, {b.shape}, "
                         f"{len(groups)}")
    outs = [outcome(float(x), float(y), band, floor) for x, y in zip(s, b)]
    wins, ties, losses = (outs.count(k) for k in ("win", "tie", "loss"))
    logr = np.log(np.maximum(s, floor)) - np.log(np.maximum(b, floor))
    names = sorted(set(groups))
    ci = None
    if len(s) and len(names) >= 2:
        index = {g: i for i, g in enumerate(names)}
        gid = np.array([index[g] for g in groups])
        sums = np.bincount(gid, weights=logr, minlength=len(names))
        counts = np.bincount(gid, minlength=len(names)).astype(float)
        draw = np.random.default_rng(seed).integers(0, len(names), size=(n_bootstrap, len(names)))
        rep = np.exp(sums[draw].sum(axis=1) / counts[draw].sum(axis=1))
        alpha = (1.0 - confidence) / 2.0
        ci = [float(np.quantile(rep, alpha)), float(np.quantile(rep, 1.0 - alpha))]
    return {"n": len(outs), "wins": wins, "ties": ties, "losses": losses, "tie_band": band,
            "resolution_floor_rad": floor, "sign_test_p": sign_test_p(wins, losses),
            "geomean_ratio": float(np.exp(logr.mean())) if len(s) else None, "ci": ci,
            "confidence": confidence, "groups": len(names), "outcomes": outs}


def sentence(v: dict, subject: str, baseline: str, what: str = "RMS", groups: str = "references") -> str:
    """One verdict in words: wins / ties / losses, the band and floor, the sign test, the ratio
    and its interval (``groups``: what the bootstrap resampled whole)."""
    head = (f"{subject} against {baseline}: **{v['wins']} wins / {v['ties']} ties / {v['losses']} losses** of "
            f"{v['n']} (tie: within {v['tie_band']:.0%}, or both below {v['resolution_floor_rad']:g} rad)")
    if not v["n"]:
        return head
    tail = f"; sign test p = {v['sign_test_p']:.2g}; geometric-mean {what} ratio {v['geomean_ratio']:.3f}"
    if v["ci"] is not None:
        tail += (f", {v['confidence']:.0%} interval [{v['ci'][0]:.3f}, {v['ci'][1]:.3f}] resampling "
                 f"{v['groups']} {groups}")
    else:
        tail += " (one reference: no interval)"
    return head + tail


def short(v: dict) -> str:
    """The verdict in a table cell: ``W / T / L, ratio [lo, hi]``."""
    ratio = "—" if v["geomean_ratio"] is None else f"{v['geomean_ratio']:.3f}"
    ci = "" if v["ci"] is None else f" [{v['ci'][0]:.3f}, {v['ci'][1]:.3f}]"
    return f"{v['wins']} / {v['ties']} / {v['losses']}, {ratio}{ci}"
