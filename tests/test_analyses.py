"""The paired difference's interval and the report's analyses, on synthetic databases with known counts."""

import csv
import io
import math
from itertools import product

import pytest
from scipy.stats import multinomial

from twoterm_cli.arms import ArmConfig
from twoterm_cli.report import load_arms
from twoterm_cli.report.render import to_csv, to_markdown
from twoterm_cli.report.tables import arms_table
from twoterm_cli.stats import paired, paired_difference_interval
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

WC = "frontier_bench"
Z = 1.959963984540054


def _wilson_closed(k, n):
    # The score interval solved by hand (not statsmodels, which the library uses).
    p = k / n
    mid = (p + Z * Z / (2 * n)) / (1 + Z * Z / n)
    half = Z / (1 + Z * Z / n) * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n))
    return mid - half, mid + half


def _newcombe10(e, f, g, h):
    """Newcombe (1998) method 10 for theta = p1 - p2, p1 = (e+f)/n, p2 = (e+g)/n, written from the paper's notation."""
    n = e + f + g + h
    p1, p2 = (e + f) / n, (e + g) / n
    l1, u1 = _wilson_closed(e + f, n)
    l2, u2 = _wilson_closed(e + g, n)
    denom = (e + f) * (g + h) * (e + g) * (f + h)
    a = e * h - f * g
    phi = 0.0 if denom == 0 else ((a - n / 2) if a > n / 2 else (0 if a >= 0 else a)) / math.sqrt(denom)
    t = p1 - p2
    dl = math.sqrt((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2)
    du = math.sqrt((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2)
    return max(-1, t - dl), min(1, t + du)


@pytest.mark.parametrize("cells", [(36, 12, 2, 0), (59, 6, 16, 80), (1, 1, 7, 12), (0, 0, 0, 10), (5, 0, 3, 2), (0, 4, 0, 6)])
def test_paired_difference_interval_matches_newcombe_method_10(cells):
    both, b, c, neither = cells
    # P(B) - P(A) with A's outcomes in both + b, B's in both + c: Newcombe's theta with the arms swapped.
    lo, hi = paired_difference_interval(both, b, c, neither)
    ref_lo, ref_hi = _newcombe10(both, c, b, neither)
    assert (lo, hi) == (pytest.approx(ref_lo, abs=1e-9), pytest.approx(ref_hi, abs=1e-9))
    d = (c - b) / sum(cells)
    assert lo <= d <= hi and -1 <= lo and hi <= 1


def test_paired_difference_interval_covers_near_95_percent():
    # Exact coverage over every table of n = 20 pairs: the hybrid score interval stays near its nominal level.
    n = 20
    for probs in [(0.3, 0.1, 0.2, 0.4), (0.05, 0.02, 0.1, 0.83), (0.4, 0.15, 0.15, 0.3)]:
        truth = probs[2] - probs[1]
        cover = 0.0
        for both, b, c in product(range(n + 1), repeat=3):
            neither = n - both - b - c
            if neither < 0:
                continue
            lo, hi = paired_difference_interval(both, b, c, neither)
            if lo <= truth <= hi:
                cover += multinomial.pmf([both, b, c, neither], n, probs)
        assert 0.92 <= cover <= 0.995, (probs, cover)


def test_paired_difference_on_seeds():
    a = {s: s < 6 for s in range(10)}
    b = {s: s < 2 or s == 8 for s in range(10)}
    r = paired(a, b)
    assert (r.both, r.b, r.c) == (2, 4, 1) and r.difference == pytest.approx(-0.3)
    assert r.interval() == pytest.approx(paired_difference_interval(2, 4, 1, 3))
    with pytest.raises(ValueError):
        paired_difference_interval(0, 0, 0, 0)


@pytest.fixture
def frontier_db(tmp_path):
    store = open_store(tmp_path / "f.db")
    run = store.start_run("synthetic", [])
    base = store.arm_id(ArmConfig(WC, "scripted"))
    conj = store.arm_id(ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat"))
    for s in range(12):
        store.record(run, base, synthetic_record(s, steps=20, tightest=0.015 if s < 5 else 0.04, success=s % 2 == 0))
        store.record(run, conj, synthetic_record(s, steps=20, tightest=0.015 if s in (0, 7) else 0.04, success=s < 8,
                                                 interventions=2))
    return store


def test_every_comparison_cell_has_the_paired_difference(frontier_db):
    t = arms_table(load_arms(frontier_db), 0.020, "frontier", "Frontier")
    assert "d hazard [95% CI]" in t.columns and "d success [95% CI]" in t.columns
    # Hazard: unfiltered seeds 0-4, conjunctive 0 and 7: both 1, b 4, c 1, neither 6.
    lo, hi = _newcombe10(1, 1, 4, 6)
    row = next(r for r in t.rows if r[0] == "Conjunctive")
    assert row[t.columns.index("d hazard [95% CI]")] == f"{-3 / 12:+.3f} [{lo:+.3f}, {hi:+.3f}]"
    rec = next(r for r in csv.DictReader(io.StringIO(to_csv(t))) if r["predicate"] == "conjunctive")
    assert float(rec["d_hazard"]) == pytest.approx(-0.25)
    assert float(rec["d_lo_hazard"]) == pytest.approx(lo) and float(rec["d_hi_hazard"]) == pytest.approx(hi)
    # Success: unfiltered even seeds, conjunctive seeds 0-7: both 4 (0,2,4,6), b 2 (8,10), c 4 (1,3,5,7), neither 2.
    lo_s, hi_s = _newcombe10(4, 4, 2, 2)
    assert float(rec["d_lo_success"]) == pytest.approx(lo_s) and float(rec["d_hi_success"]) == pytest.approx(hi_s)
    assert any("Newcombe" in n for n in t.notes)
    assert "d hazard [95% CI]" in to_markdown(t)
