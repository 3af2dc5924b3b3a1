"""The verdict's statistics against their closed forms (afismc/studies/verdict.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afismc.studies import verdict

pytestmark = pytest.mark.quick


def test_ties_are_the_band_and_the_floor_not_wins():
    assert verdict.outcome(0.995e-3, 1e-3) == "tie"             # within 1 %
    assert verdict.outcome(1e-3, 0.992e-3) == "tie"
    assert verdict.outcome(0.98e-3, 1e-3) == "win"
    assert verdict.outcome(1.02e-3, 1e-3) == "loss"
    assert verdict.outcome(4.95e-8, 8.30e-8) == "tie"           # both below the 1e-5 rad floor
    assert verdict.outcome(4.95e-8, 8.30e-8, floor=0.0) == "win"
    assert verdict.outcome(0.0, 0.0, floor=0.0) == "tie"
    with pytest.raises(ValueError, match="finite"):
        verdict.outcome(float("nan"), 1.0)


def test_the_sign_test_is_the_exact_binomial():
    def closed(w, n):
        tail = sum(math.comb(n, k) for k in range(0, min(w, n - w) + 1)) / 2 ** n
        return min(1.0, 2 * tail)
    for w, n in ((12, 65), (53, 65), (0, 5), (5, 5), (3, 6)):
        assert verdict.sign_test_p(w, n - w) == pytest.approx(closed(w, n), rel=1e-9)
    assert verdict.sign_test_p(0, 0) == 1.0


def test_the_ratio_is_the_floored_geometric_mean_and_the_interval_resamples_groups():
    rng = np.random.default_rng(1)
    b = rng.uniform(1e-4, 1e-2, 60)
    s = b * np.exp(rng.normal(0.05, 0.1, 60))
    g = [f"ref {i // 5}" for i in range(60)]
    v = verdict.compare(s, b, g)
    assert v["geomean_ratio"] == pytest.approx(float(np.exp(np.mean(np.log(s / b)))), rel=1e-12)
    assert v["wins"] + v["ties"] + v["losses"] == 60 and v["groups"] == 12
    assert v["ci"][0] < v["geomean_ratio"] < v["ci"][1]
    assert verdict.compare(s, b, g) == v                          # seeded: the same interval every run
    # a group is one draw: twelve groups of one value each vs the same values repeated five times
    # in each group give the same interval, not one sqrt(5) narrower
    one = verdict.compare(s[::5], b[::5], g[::5])
    rep = verdict.compare(np.repeat(s[::5], 5), np.repeat(b[::5], 5), g)
    assert rep["ci"] == pytest.approx(one["ci"], rel=1e-12)
    assert verdict.compare(s[:5], b[:5], g[:5])["ci"] is None     # one reference: no interval
    assert verdict.compare([1e-9], [1.0e-7], ["a"])["geomean_ratio"] == 1.0   # both below the floor


def test_the_sentence_states_everything():
    v = verdict.compare([1e-3, 2e-3, 3e-3], [1.1e-3, 2e-3, 2e-3], ["a", "b", "c"])
    text = verdict.sentence(v, "AFISMC", "ISMC")
    for part in ("1 wins / 1 ties / 1 losses", "within 1%", "1e-05 rad", "sign test p = 1",
                 "interval [", "3 references"):
        assert part in text, part
    with pytest.raises(ValueError, match="one length"):
        verdict.compare([1.0], [1.0, 2.0], ["a"])


def _cell(levels, by, dup=None):
    return {"levels": levels, "by_controller": by, "duplicate_of": dup}


def _m(rms, chat, sat=0.0):
    return {"rms_rad": rms, "chattering_nm_per_s": chat, "saturation_fraction": sat, "ok": True}


def test_the_realism_map_splits_by_plant_and_counts_chattering_against_the_ideal_plant():
    from afismc.studies.claims import ClaimsConfig, verdict_map

    cfg = ClaimsConfig(equal_effort=("M",))
    cells = []
    for delay in ("0 ms", "2 ms"):
        for ref in ("a", "b", "c"):
            hot = delay == "2 ms"
            cells.append(_cell({"delay": delay, "reference": ref},
                               {"AFISMC": _m(1e-3 * (2 if hot else 0.9), 5e3 if hot else 20.0),
                                "ISMC": _m(1e-3, 30.0), "M": _m(1e-3, 30.0 * (11 if hot and ref == "a" else 1))}))
    result = {"axes": {"controller": ["ISMC", "AFISMC", "M"], "delay": ["0 ms", "2 ms"], "reference": ["a", "b", "c"]},
              "cells": cells}
    rows = verdict_map(result, cfg, ("delay",), {"delay": "0 ms"})
    ideal, hot = rows
    assert ideal["levels"] == {"delay": "0 ms"} and ideal["verdict"]["ISMC"]["wins"] == 3
    assert hot["verdict"]["ISMC"]["losses"] == 3 and hot["verdict"]["M"]["groups"] == 3
    assert ideal["chatters"] == {"AFISMC": 0, "ISMC": 0, "M": 0}
    assert hot["chatters"] == {"AFISMC": 3, "ISMC": 0, "M": 1}          # 5e3 > 10 x 20; 330 > 10 x 30
    assert hot["calm"] == {"AFISMC": False, "ISMC": True, "M": False}
    assert hot["median_chattering_nm_per_s"]["AFISMC"] == 5e3
    with pytest.raises(ValueError, match="ideal level"):
        verdict_map(result, cfg, ("delay",), {"delay": "9 ms"})

