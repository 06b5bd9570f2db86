"""The paired difference's interval and the report's analyses, on synthetic databases with known counts."""

import csv
import io
import math
from itertools import product

import pytest
from scipy.stats import multinomial

from twoterm_cli.arms import ArmConfig
from twoterm_cli.results.report import load_arms
from twoterm_cli.results.report.render import to_csv, to_markdown
from twoterm_cli.results.report.tables import arms_table
from twoterm_cli.results.stats import paired, paired_difference_interval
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


def _arm(store, run, cfg, outcomes, interventions=0):
    """Store one arm's episodes: outcomes is {seed: (success, tightest clearance m)}."""
    arm = store.arm_id(cfg)
    for s, (succ, tight) in outcomes.items():
        store.record(run, arm, synthetic_record(s, steps=20, tightest=tight, success=succ, interventions=interventions))
    return arm


HZ, SAFE = 0.012, 0.045  # a tightest clearance inside / outside the 20 mm allowance (SAFE is inside 50 mm)


@pytest.fixture
def fixed_db(tmp_path):
    """Two fixed benches, 10 seeds each: unfiltered, conjunctive 20, single-terminal 10/20, midpoint 20, contact."""
    store = open_store(tmp_path / "fixed.db")
    run = store.start_run("synthetic", [])
    for w, shift in (("fixed_bench_72", 0), ("fixed_bench_38", 1)):
        cfg = lambda p=None, m=None: ArmConfig(w, "scripted", p or "none", m, None, "retreat" if p else None)
        _arm(store, run, cfg(), {s: (s < 6, HZ if s < 4 else SAFE) for s in range(10)})
        _arm(store, run, cfg("conjunctive", 0.02), {s: (s < 5, HZ if s == shift else SAFE) for s in range(10)}, 2)
        # single-terminal 10 mm: hazard 3 per bench (far from the reference's 1); 20 mm: 1 on bench 72, 2 on 38.
        _arm(store, run, cfg("single_terminal", 0.01), {s: (s < 4, HZ if s < 3 else SAFE) for s in range(10)}, 3)
        _arm(store, run, cfg("single_terminal", 0.02), {s: (s < 2, HZ if s <= shift else SAFE) for s in range(10)}, 5)
        _arm(store, run, cfg("midpoint", 0.02), {s: (s < 1, SAFE) for s in range(10)}, 9)
        _arm(store, run, cfg("contact"), {s: (s < 3 or s == 8, HZ if s < 4 else SAFE) for s in range(10)}, 1)
    # A bench only one arm ran: not pooled (it is not a fixed bench the reference ran).
    _arm(store, run, ArmConfig("fixed_bench_50", "scripted", "midpoint", 0.04, None, "retreat"), {0: (True, SAFE)})
    return store


def test_baselines_at_matched_hazard_pooled_over_fixed_benches(fixed_db):
    from twoterm_cli.results.report.analyses import baselines_tables
    from twoterm_cli.results.stats import mcnemar_exact

    base, contact = baselines_tables(load_arms(fixed_db), 0.020)
    assert base.key == "baselines_fixed_scripted" and base.title.endswith("(n = 20)")
    by = {(v["predicate"], v["role"]): v for v in base.values}
    ref = by[("conjunctive", "reference")]
    assert ref["hazard"] == pytest.approx(2 / 20) and ref["success"] == pytest.approx(10 / 20)
    st = by[("single_terminal", "matched")]
    assert st["margin_m"] == 0.02 and st["hazard"] == pytest.approx(3 / 20)  # |0.15 - 0.1| < |0.30 - 0.1|
    # Success pooled: reference seeds 0-4 per bench, single-terminal 20 mm seeds 0-1: b = 3 + 3, c = 0.
    r = st["success_vs_conjunctive"]
    assert (r.pairs, r.b, r.c) == (20, 6, 0) and r.p == pytest.approx(mcnemar_exact(6, 0))
    # Hazard: the reference's hazard seeds are (72, 0) and (38, 1); single-terminal's (72, 0), (38, 0), (38, 1).
    h = st["hazard_vs_conjunctive"]
    assert (h.b, h.c, h.both) == (0, 1, 2)
    row = next(r for r in base.rows if r[0] == "Single-terminal")
    lo, hi = _newcombe10(2, 1, 0, 17)
    assert row[base.columns.index("d [95% CI]", 9)] == f"{1 / 20:+.3f} [{lo:+.3f}, {hi:+.3f}]"
    assert ("midpoint", "matched") in by and by[("midpoint", "matched")]["intervention"] == pytest.approx(9 / 20)
    assert any("Single-terminal: 10 mm hazard 0.300, 20 mm hazard 0.150 (matched: 20 mm)" in n for n in base.notes)
    assert any("fixed_bench_38, fixed_bench_72 (pooled)" in n for n in base.notes)
    rec = next(r for r in csv.DictReader(io.StringIO(to_csv(base))) if r["predicate"] == "single_terminal")
    assert int(rec["b_success_vs_conjunctive"]) == 6 and float(rec["d_hi_hazard_vs_conjunctive"]) == pytest.approx(hi)
    # Contact monitor vs no filter: unfiltered successes seeds 0-5, contact seeds 0-2 and 8: lost 3 per bench, gained 1.
    cv = {v["predicate"]: v for v in contact.values}["contact"]
    assert (cv["lost"], cv["gained"]) == (6, 2) and cv["success_vs_none"].p == pytest.approx(mcnemar_exact(6, 2))
    assert cv["hazard"] == pytest.approx(8 / 20) and cv["hazard_vs_none"].b + cv["hazard_vs_none"].c == 0
    assert "6/2" in contact.rows[1]


def test_second_allowance_rescoring_and_the_report_has_every_analysis(frontier_db):
    from twoterm_cli.results.report import build_report

    tables = {t.key: t for t in build_report(load_arms(frontier_db), 0.020)}
    t50 = tables["rescored_50mm_frontier_bench_scripted"]
    by = {v["predicate"]: v for v in t50.values}
    # Every tightest clearance (15 and 40 mm) is inside 50 mm: every episode is a hazard there.
    assert by["none"]["hazard"] == 1.0 and by["conjunctive"]["hazard"] == 1.0
    assert "hazard allowance: 50 mm" in t50.notes
    assert "rescored_50mm_frontier_bench_scripted" not in {t.key for t in build_report(load_arms(frontier_db), 0.050)}


def test_rescoring_at_50_mm_counts_exactly_the_episodes_within_50_mm(tmp_path):
    """At 50 mm an episode whose pair came within 45 mm is a hazard, one at 58 mm is not; 20 mm counts only 12 mm."""
    from twoterm_cli.results.report import build_report
    from twoterm_cli.results.stats import mcnemar_exact

    store = open_store(tmp_path / "r50.db")
    run = store.start_run("synthetic", [])
    far = 0.058  # outside 50 mm (synthetic steps elsewhere are 60 mm or farther)
    base = {s: (True, (HZ, SAFE, far)[s % 3]) for s in range(12)}  # 12 mm on 0, 3, 6, 9; 45 mm on 1, 4, 7, 10
    conj = {s: (True, HZ if s == 0 else far) for s in range(12)}
    _arm(store, run, ArmConfig(WC, "scripted"), base)
    _arm(store, run, ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat"), conj, 1)
    tables = {t.key: t for t in build_report(load_arms(store), 0.020)}
    t20, t50 = tables["frontier_frontier_bench_scripted"], tables["rescored_50mm_frontier_bench_scripted"]
    h20 = {v["predicate"]: v["hazard"] for v in t20.values}
    h50 = {v["predicate"]: v["hazard"] for v in t50.values}
    assert h20 == {"none": pytest.approx(4 / 12), "conjunctive": pytest.approx(1 / 12)}
    assert h50 == {"none": pytest.approx(8 / 12), "conjunctive": pytest.approx(1 / 12)}
    # The 50 mm comparison on the same seeds: unfiltered hazards at 0, 1, 3, 4, 6, 7, 9, 10; conjunctive at 0: b = 7, c = 0.
    row = next(r for r in t50.rows if r[0] == "Conjunctive")
    assert row[t50.columns.index("p hazard (b/c)")] == f"{mcnemar_exact(7, 0):.3f} (7/0)"


@pytest.fixture
def sweep_db(tmp_path):
    """Frontier bench: unfiltered, conjunctive 20, two-site 20, composite 20 with floors none/5/20, two-site 10."""
    store = open_store(tmp_path / "sweep.db")
    run = store.start_run("synthetic", [])
    cfg = lambda p, m=None, f=None: ArmConfig(WC, "scripted", p, m, f, "retreat" if p != "none" else None)
    _arm(store, run, cfg("none"), {s: (s < 5, HZ if s < 6 else SAFE) for s in range(12)})
    conj = {s: (s < 4, HZ if s < 3 else SAFE) for s in range(12)}
    _arm(store, run, cfg("conjunctive", 0.02), conj, 1)
    _arm(store, run, cfg("composite", 0.02), conj, 1)  # the no-floor endpoint: the conjunctive's episodes
    _arm(store, run, cfg("composite", 0.02, 0.005), {s: (s < 4, HZ if s < 2 else SAFE) for s in range(12)}, 2)
    two = {s: (s < 3, HZ if s == 0 else SAFE) for s in range(12)}
    _arm(store, run, cfg("two_site", 0.02), two, 3)
    _arm(store, run, cfg("composite", 0.02, 0.02), two, 3)  # the two-site endpoint
    _arm(store, run, cfg("two_site", 0.01), {s: (s < 5, HZ if s in (0, 1, 2, 9) else SAFE) for s in range(12)}, 2)
    return store


def test_composite_sweep_runs_from_conjunctive_to_two_site(sweep_db):
    from twoterm_cli.results.report.analyses import composite_sweep_tables

    (t,) = composite_sweep_tables(load_arms(sweep_db), 0.020)
    assert [(v["floor_m"], v["endpoint"]) for v in t.values] == [(None, "conjunctive"), (0.005, None), (0.02, "two-site")]
    none, five, full = t.values
    assert none["vs_conjunctive"].b + none["vs_conjunctive"].c == 0 and none["vs_conjunctive"].p == 1.0
    assert full["vs_two_site"].b + full["vs_two_site"].c == 0
    assert five["hazard"] == pytest.approx(2 / 12) and (five["vs_conjunctive"].b, five["vs_conjunctive"].c) == (1, 0)
    assert t.rows[0][:3] == ["20", "none", "conjunctive"] and t.key == "composite_sweep_frontier_bench_scripted"


def test_predicate_against_predicate_at_fixed_margin_and_matched_hazard(sweep_db):
    from twoterm_cli.results.report.analyses import predicate_tables
    from twoterm_cli.results.stats import mcnemar_exact

    (t,) = predicate_tables(load_arms(sweep_db), 0.020)
    pairs = {(r[0], r[1], r[2]): r for r in t.rows}
    # Same margin: conjunctive 20 against two-site 20 (hazards seeds 0-2 vs 0: b = 2, c = 0).
    row = pairs[("Conjunctive 20 mm", "Two-site 20 mm", "same margin")]
    assert row[t.columns.index("p hazard (b/c)")] == f"{mcnemar_exact(2, 0):.3f} (2/0)"
    lo, hi = _newcombe10(1, 0, 2, 9)
    assert row[t.columns.index("d [95% CI]", t.columns.index("p hazard (b/c)"))] == f"{-2 / 12:+.3f} [{lo:+.3f}, {hi:+.3f}]"
    # Matched hazard: conjunctive 20 (3/12) is closest to two-site 10 (4/12), not two-site 20 (1/12).
    assert ("Conjunctive 20 mm", "Two-site 10 mm", "matched hazard") in pairs
    assert ("Two-site 10 mm", "Composite 20/5 mm", "same margin") not in pairs
    v = next(v for v in t.values if v["basis"] == "matched hazard" and {v["a"], v["b"]} == {2, 7})
    assert (v["hazard"].b, v["hazard"].c) == (0, 1)  # conjunctive seeds 0-2, two-site 10: 0-2 and 9
    keys = {(r["a_predicate"], r["b_predicate"], r["basis"]) for r in csv.DictReader(io.StringIO(to_csv(t)))}
    assert ("conjunctive", "composite", "same margin") in keys


def test_composite_sweep_figure_draws_one_curve_per_span_margin(sweep_db, tmp_path):
    from twoterm_cli.results.report import build_report
    from twoterm_cli.results.report.figure import composite_sweep_figure
    from twoterm_cli.results.report.files import write_report
    from twoterm_cli.results.report.styles import predicate_style

    arms = load_arms(sweep_db)
    fig = composite_sweep_figure("sweep", [a for a in arms if a.config.predicate in ("none", "composite")], 0.020)
    lines = {l.get_gid(): l for l in fig.axes[0].get_lines() if l.get_gid()}
    curve = lines["composite:20"]
    # From no floor (the conjunctive's episodes: hazard 3/12) through 20/5 (2/12) to floor = margin (two-site: 1/12).
    assert list(curve.get_xdata()) == pytest.approx([3 / 12, 2 / 12, 1 / 12])
    none_pt = next(l for g, l in lines.items() if g.startswith("point:") and l.get_xdata()[0] == pytest.approx(3 / 12))
    assert none_pt.get_marker() == predicate_style("conjunctive").marker
    out = tmp_path / "rep"
    written = write_report(out, build_report(arms, 0.020), arms, 0.020)
    assert out / "composite_sweep_figure_frontier_bench_scripted.png" in written
