"""Statistics and reports on a synthetic database with known counts."""

import csv
import functools
import io

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.results.report import build_report, load_arms
from twoterm_cli.results.report.figure import MIN_SPAN, _span, coincident_groups, frontier_figure, frontier_series, off_frontier_arms
from twoterm_cli.results.report.styles import predicate_style
from twoterm_cli.results.report.render import to_csv, to_latex, to_markdown
from twoterm_cli.results.report.tables import arms_table, fallback_tables
from twoterm_cli.results.stats import (matched_episodes_needed, mcnemar_exact, mcnemar_power, min_detectable_difference, paired,
                                  wilson)
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

WC = "frontier_bench"


def test_mcnemar_exact_hand_values():
    assert mcnemar_exact(12, 0) == pytest.approx(2 * 0.5**12)
    assert mcnemar_exact(0, 12) == pytest.approx(2 * 0.5**12)
    assert mcnemar_exact(7, 7) == 1.0
    assert mcnemar_exact(0, 0) == 1.0
    # b=1, c=5: 2 * P(X <= 1), X ~ Bin(6, 1/2) = 2 * 7/64
    assert mcnemar_exact(1, 5) == pytest.approx(14 / 64)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def test_paired_uses_only_shared_seeds():
    a = {0: True, 1: True, 2: False, 3: True}
    b = {1: False, 2: False, 3: True, 9: False}
    p = paired(a, b)
    assert (p.pairs, p.b, p.c) == (3, 1, 0)
    assert p.rate_a == pytest.approx(2 / 3) and p.rate_b == pytest.approx(1 / 3)
    assert p.difference == pytest.approx(-1 / 3)


def test_wilson_interval():
    lo, hi = wilson(5, 20)
    assert lo == pytest.approx(0.1119, abs=1e-4) and hi == pytest.approx(0.4687, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


# Arms: (predicate, margin, fallback) -> per-seed (success, tightest clearance m) for seeds 0..9.
SPEC = {
    ("none", None, None): [(i < 5, 0.015 if i < 4 else 0.035) for i in range(10)],  # success .5, hazard@20 .4, @40 1.0
    ("conjunctive", 0.02, "retreat"): [(i < 4, 0.015 if i < 1 else 0.035) for i in range(10)],  # .4, .1
    ("two_site", 0.01, "retreat"): [(i < 6, 0.015 if i < 2 else 0.050) for i in range(10)],  # .6, .2, @40 .2
    ("conjunctive", 0.02, "hold"): [(i < 1, 0.015 if i < 1 else 0.035) for i in range(10)],  # .1, .1
}


@pytest.fixture
def synthetic_db(tmp_path):
    db = tmp_path / "synthetic.db"
    store = open_store(db)
    run = store.start_run("synthetic", [])
    for (p, m, f), eps in SPEC.items():
        arm = store.arm_id(ArmConfig(WC, "scripted", p, m, None, f))
        for seed, (succ, tight) in enumerate(eps):
            store.record(run, arm, synthetic_record(seed, steps=20, tightest=tight, success=succ, interventions=2 if f else 0))
    # An extra seed only the unfiltered arm has: must not enter matched comparisons.
    store.record(run, 1, synthetic_record(99, steps=20, tightest=0.001, success=True))
    return db, store


def test_frontier_table_numbers_in_all_formats(synthetic_db):
    db, store = synthetic_db
    arms = [a for a in load_arms(store) if a.config.fallback in (None, "retreat")]
    t = arms_table(arms, 0.020, "frontier", "Frontier")
    by = {(v["predicate"], v["margin_m"]): v for v in t.values}
    assert by[("none", None)]["success"] == 0.5 and by[("none", None)]["hazard"] == 0.4
    assert by[("conjunctive", 0.02)]["success"] == 0.4 and by[("conjunctive", 0.02)]["hazard"] == 0.1
    assert by[("two_site", 0.01)]["hazard"] == pytest.approx(0.2)
    assert by[("conjunctive", 0.02)]["intervention"] == pytest.approx(0.1)
    # Hazard: unfiltered 4/10 vs conjunctive 1/10 on matched seeds, b=3, c=0.
    assert by[("conjunctive", 0.02)]["p_hazard"] == pytest.approx(mcnemar_exact(3, 0))
    assert "matched episodes: 10" in t.notes
    md = to_markdown(t)
    assert "| Conjunctive | 20 | -- | retreat | 10 | 0.400 | 0.100 | 10.0% |" in md
    # CSV: numbers, with the context, the counts and Wilson bounds, the discordant counts behind each p.
    rows = list(csv.DictReader(io.StringIO(to_csv(t))))
    assert {"workcell", "policy", "allowance_mm", "n", "success_k", "success_n", "success_lo", "success_hi",
            "hazard_k", "hazard_lo", "hazard_hi", "p_hazard", "b_hazard", "c_hazard", "mdd_hazard"} <= set(rows[0])
    two = next(r for r in rows if r["predicate"] == "two_site")
    assert (two["workcell"], two["policy"], float(two["allowance_mm"]), int(two["n"])) == (WC, "scripted", 20.0, 10)
    assert (int(two["success_k"]), int(two["success_n"]), float(two["success"])) == (6, 10, 0.6)
    assert float(two["margin_mm"]) == 10.0 and two["floor_mm"] == ""
    lo, hi = wilson(2, 10)
    assert float(two["hazard_lo"]) == pytest.approx(lo) and float(two["hazard_hi"]) == pytest.approx(hi)
    # Hazard: unfiltered seeds 0-3 vs two-site seeds 0-1: b=2, c=0.
    assert (int(two["b_hazard"]), int(two["c_hazard"])) == (2, 0)
    assert float(two["p_hazard"]) == pytest.approx(mcnemar_exact(2, 0))
    # 'none' is a stored name in predicate and noise_kind, and the MDD's value where nothing is detectable.
    cells = [c for r in rows for k, c in r.items() if k not in ("predicate", "noise_kind") and not k.startswith("mdd_")]
    assert not any(c in ("--", "none") or c.endswith("%") for c in cells)
    assert all(c == "none" or c == "" or float(c) >= 0 for r in rows for k, c in r.items() if k.startswith("mdd_"))
    for r in rows:
        for k in ("n", "success", "hazard", "success_lo", "p_success", "mdd_success", "intervention"):
            if r[k] and not (k.startswith("mdd_") and r[k] == "none"):  # MDD: a number, or "none" (nothing detectable)
                float(r[k])  # every filled cell of a numeric column parses as a number
    tex = to_latex(t)
    assert "\\toprule" in tex and "Conjunctive & 20 & -- & retreat & 10 & 0.400 & 0.100 & 10.0\\% &" in tex
    # The display formats keep p with its discordant counts and the MDD.
    conj = next(r for r in t.rows if r[0] == "Conjunctive")
    assert conj[t.columns.index("p hazard (b/c)")] == f"{mcnemar_exact(3, 0):.3f} (3/0)"
    assert t.title.endswith("(n = 10)")
    assert any("too few for any test to detect a difference of 0.1" in n for n in t.notes)


def test_fallback_table(synthetic_db):
    _, store = synthetic_db
    (t,) = fallback_tables(load_arms(store), 0.020)
    vals = {v["fallback"]: v for v in t.values}
    assert vals["hold"]["success"] == pytest.approx(0.1)
    # Success, retreat 4/10 vs hold 1/10: b=3, c=0.
    assert vals["hold"]["p_success_vs_retreat"] == pytest.approx(mcnemar_exact(3, 0))
    assert vals[None]["success"] == 0.5


def test_rescoring_at_a_larger_allowance(synthetic_db):
    _, store = synthetic_db
    arms = load_arms(store)
    base = next(a for a in arms if not a.config.filtered)
    two = next(a for a in arms if a.config.predicate == "two_site")
    assert base.hazard_rate(0.020) == pytest.approx(5 / 11)  # seed 99 included when unmatched
    assert base.hazard_rate(0.040) == 1.0
    assert two.hazard_rate(0.040) == pytest.approx(0.2) and two.hazard_rate(0.050) == 1.0
    # Exactly the episodes whose stored clearance is under the allowance turn into hazards.
    flipped = {s for s, e in base.episodes.items() if e.hazard(0.040) and not e.hazard(0.020)}
    assert flipped == set(range(4, 10))


def test_figure_series_coordinates_and_labels(synthetic_db):
    _, store = synthetic_db
    arms = [a for a in load_arms(store, seeds=set(range(10)))]
    series = frontier_series(arms, 0.020)
    # The hold arm is a fallback comparison at one operating point: the fallback figure's, not a frontier series.
    assert set(series) == {"No filter", "Conjunctive", "Two-site"}
    assert [p["fallback"] for p in series["Conjunctive"]] == ["retreat"]
    assert [(p["x"], p["y"], p["label"]) for p in series["Two-site"]] == [(pytest.approx(0.2), pytest.approx(0.6), "10 mm")]
    fig = frontier_figure({WC: arms}, 0.020)
    ax = fig.axes[0]
    lines = {l.get_gid(): l for l in ax.get_lines() if l.get_gid()}
    assert set(lines) == set(series)
    assert list(lines["Conjunctive"].get_xdata()) == [pytest.approx(0.1)]
    assert list(lines["No filter"].get_ydata()) == [pytest.approx(0.5)]
    texts = sorted(t.get_text() for t in ax.texts if t.get_text().endswith("mm"))
    assert texts == ["10 mm", "20 mm"]
    # Series colours and markers come from the one style table; the unfiltered arm is the black star.
    drawn = [l for l in ax.get_lines() if l.get_marker() == "*" and l.get_markersize() > 0]
    assert drawn and all(l.get_color() == "black" for l in drawn)
    conj = predicate_style("conjunctive")
    assert any(l.get_color() == conj.color and l.get_marker() == conj.marker and l.get_markersize() > 0 for l in ax.get_lines())
    # Error bars in the series' own colour.
    from matplotlib.collections import LineCollection

    bar_colours = {tuple(c.get_colors()[0]) for c in ax.collections if isinstance(c, LineCollection)}
    from matplotlib.colors import to_rgba

    assert to_rgba(conj.color, 0.45) in bar_colours
    # The legend names n and sits outside the axes (it never covers data).
    leg = ax.get_legend()
    assert any("n = 10" in t.get_text() for t in leg.get_texts())
    fig.canvas.draw()
    lb, ab = leg.get_window_extent(), ax.get_window_extent()
    assert lb.x0 >= ab.x1
    # A 0.1 spread of hazards does not fill the axis: it spans at least MIN_SPAN, and says where it starts.
    x0, x1 = ax.get_xlim()
    assert x1 - x0 >= MIN_SPAN


def test_styles_are_stable_and_cover_the_registry():
    from twoterm_cli.filter.registry import FALLBACKS, PREDICATES
    from twoterm_cli.results.report.styles import PREDICATE_STYLES, UNFILTERED, Style, fallback_style

    # Every registered kind has a style: its own, or the default grey the docstring promises (a new kind needs no entry).
    assert all(isinstance(predicate_style(p), Style) and predicate_style(p) != UNFILTERED for p in PREDICATES)
    assert all(isinstance(fallback_style(f), Style) and fallback_style(f) != UNFILTERED for f in FALLBACKS)
    assert len({(s.color, s.marker) for s in PREDICATE_STYLES.values()}) == len(PREDICATE_STYLES)
    assert predicate_style("none") == UNFILTERED == fallback_style(None) and UNFILTERED.marker == "*"
    assert predicate_style("unregistered_kind") == predicate_style("unregistered_kind")  # same grey each time


def test_coincident_points_are_grouped_and_the_rest_stay_alone():
    # Grouped, not moved: the figure draws a group nested at its exact rates (tests/test_figures.py).
    assert coincident_groups([(0.1, 0.5), (0.1, 0.5), (0.1005, 0.5), (0.4, 0.2)]) == [[0, 1, 2], [3]]


def test_axis_span_never_zooms_below_the_minimum():
    lo, hi = _span(0.40, 0.43)
    assert hi - lo >= MIN_SPAN and lo <= 0.40 and hi >= 0.43
    lo, hi = _span(0.0, 0.01)
    assert lo < 0 <= 0.01 < hi and hi - lo >= MIN_SPAN


def test_report_command_writes_files(synthetic_db, tmp_path):
    db, _ = synthetic_db
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(out), "--allowance", "40"])
    assert r.exit_code == 0, r.output
    assert "hazard allowance: 40 mm" in r.output
    names = {p.name for p in out.iterdir()}
    assert {"reach.md", "reach.csv", "reach.tex", "frontier_figure_frontier_bench_scripted.png"} <= names
    assert "frontier.png" not in names  # one workcell and policy: it would repeat frontier_figure_*
    assert any(n.startswith("fallback_") and n.endswith(".tex") for n in names)
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--workcell", "nope"])
    assert r.exit_code == 2 and "no finished episodes" in r.output
    r = CliRunner().invoke(app, ["report", "--db", str(tmp_path / "none.db")])
    assert r.exit_code == 2 and "no database" in r.output


def test_build_report_tables(synthetic_db):
    _, store = synthetic_db
    keys = [t.key for t in build_report(load_arms(store), 0.020)]
    assert keys[0] == "reach" and any(k.startswith("frontier_") for k in keys) and any(k.startswith("fallback_") for k in keys)


# Power of McNemar's exact test, against computations that share nothing with twoterm_cli.results.stats's.

@functools.lru_cache(maxsize=None)
def _p(b, c):
    return mcnemar_exact(b, c)  # scipy's binomtest: the test itself, not the power code's critical values


def _enumerated_power(n, p10, p01, alpha=0.05):
    """Sum the multinomial probability of every (b, c) the exact test (scipy's binomtest) rejects."""
    from math import comb

    rest = 1 - p10 - p01
    total = 0.0
    for b in range(n + 1):
        for c in range(n + 1 - b):
            if _p(b, c) <= alpha:
                total += comb(n, b) * comb(n - b, c) * p10**b * p01**c * rest ** (n - b - c)
    return total


@pytest.mark.parametrize("n,p10,p01", [(20, 0.1, 0.3), (30, 0.05, 0.25), (25, 0.2, 0.2), (12, 0.0, 0.5), (40, 0.12, 0.03)])
def test_power_matches_enumeration(n, p10, p01):
    got = mcnemar_power(n, p10 + p01, p01 - p10)
    assert got == pytest.approx(_enumerated_power(n, p10, p01), abs=1e-9)


def test_power_matches_a_seeded_simulation():
    import numpy as np

    rng = np.random.default_rng(20261217)
    n, p10, p01, sims = 192, 0.06, 0.14, 4000
    bc = rng.multinomial(n, [p10, p01, 1 - p10 - p01], size=sims)[:, :2]
    rejected = sum(_p(int(b), int(c)) <= 0.05 for b, c in bc)
    exact = mcnemar_power(n, p10 + p01, p01 - p10)
    se = (exact * (1 - exact) / sims) ** 0.5
    assert abs(rejected / sims - exact) < 4 * se
    assert 0.5 < exact < 0.95  # a case where power is neither trivial nor certain


def test_power_edges_and_bad_input():
    assert mcnemar_power(100, 0.2, 0.0) < 0.05  # the null: at most the size of the test
    assert mcnemar_power(5, 1.0, 1.0) == 0.0  # five one-way pairs give p = 0.0625 > 0.05
    assert mcnemar_power(6, 1.0, 1.0) == pytest.approx(1.0)  # six give p = 0.03125
    assert mcnemar_power(0, 0.2, 0.1) == 0.0
    with pytest.raises(ValueError, match="discordance rate of at least"):
        mcnemar_power(100, 0.05, 0.1)
    with pytest.raises(ValueError):
        mcnemar_power(100, 0.2, 0.1, alpha=1.5)


def test_minimum_detectable_difference_is_where_power_crosses_80_percent():
    for n, pd in [(192, 0.2), (64, 0.3), (32, 0.5)]:
        mdd = min_detectable_difference(n, pd)
        assert mcnemar_power(n, pd, mdd) >= 0.8 > mcnemar_power(n, pd, mdd - 2e-4)
        if n <= 32:
            assert _enumerated_power(n, (pd - mdd) / 2, (pd + mdd) / 2) >= 0.8
    assert min_detectable_difference(192, 0.2) < min_detectable_difference(64, 0.2)  # more pairs, smaller MDD
    assert min_detectable_difference(16, 0.05) is None  # under one discordant pair expected: nothing detectable
    assert min_detectable_difference(10, 0.0) is None
    # The best case over discordance rates (all discordant pairs one way): power is P(Bin(n, d) >= 6).
    from scipy.stats import binom

    best = min_detectable_difference(64)
    assert binom.sf(5, 64, best) >= 0.8 > binom.sf(5, 64, best - 2e-4)


def test_matched_episodes_needed_is_the_first_n_reaching_the_power():
    n = matched_episodes_needed(0.3, 0.15)
    assert mcnemar_power(n, 0.3, 0.15) >= 0.8
    assert all(mcnemar_power(m, 0.3, 0.15) < 0.8 for m in range(1, n))
    assert matched_episodes_needed(0.3, 0.15, power=0.9) > n
    big = matched_episodes_needed(0.02, 0.01)  # a rare discordance: thousands of pairs
    assert big > 1000 and mcnemar_power(big, 0.02, 0.01) >= 0.8 > mcnemar_power(big - 1, 0.02, 0.01)


def test_power_command(tmp_path):
    r = CliRunner().invoke(app, ["power", "--p-discordant", "0.3", "--difference", "0.15"])
    assert r.exit_code == 0, r.output
    assert str(matched_episodes_needed(0.3, 0.15)) in r.output.split()
    r = CliRunner().invoke(app, ["power", "--p-discordant", "0.05", "--difference", "0.1"])
    assert r.exit_code == 2 and "discordance rate of at least" in r.output


# The whole report: every kind of table, an error seed, a refined margin, offline occupancy, sensing noise.

def _rich_db(tmp_path):
    from dataclasses import replace

    db = tmp_path / "rich.db"
    store = open_store(db)
    run = store.start_run("frontier", [])
    for (p, m, f), eps in SPEC.items():
        arm = store.arm_id(ArmConfig(WC, "scripted", p, m, None, f))
        for seed, (succ, tight) in enumerate(eps):
            store.record(run, arm, synthetic_record(seed, steps=20, tightest=tight, success=succ, interventions=2 if f else 0))
    noisy = store.arm_id(ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat", noise_kind="terminal", noise_sigma_m=0.005))
    for seed in range(10):
        store.record(run, noisy, synthetic_record(seed, steps=20, tightest=0.015 if seed < 3 else 0.04, success=seed < 4,
                                                  interventions=2))
    # Seed 10 of the conjunctive arm ended in a simulation error: dropped from its tables, and said so.
    conj = store.arm_id(ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat"))
    store.record(run, conj, replace(synthetic_record(10, steps=20), status="error", error="MuJoCo went unstable", success=None))
    contact = store.arm_id(ArmConfig(WC, "scripted", "contact", None, None, "retreat"))
    for seed in range(10):
        store.record(run, contact, synthetic_record(seed, steps=20, tightest=0.015 if seed < 2 else 0.04, success=seed < 3,
                                                    interventions=1))
    refine = store.start_run("refine", [])
    ref = store.arm_id(ArmConfig(WC, "scripted", "conjunctive", 0.015, None, "retreat"))
    for seed in range(10):
        store.record(refine, ref, synthetic_record(seed, steps=20, tightest=0.015 if seed < 2 else 0.04, success=seed < 5,
                                                   interventions=2))
    occ_run = store.start_run("occupancy", [])
    occ = store.arm_id(ArmConfig("reach_bench", "scripted", extra={"occupancy": [["conjunctive", 0.01], ["two_site", 0.01]]}))
    for seed in range(10):
        # 500 steps an episode, 5000 in all: one active step of the conjunctive predicate is 0.020%.
        rec = synthetic_record(seed, steps=500, tightest=0.03, success=True)
        acts = {("conjunctive", 0.01): 1 if seed == 0 else 0, ("two_site", 0.01): 40}
        store.record(occ_run, occ, replace(rec, activations=acts))
    return db, store


def test_occupancy_rates_show_one_step_in_thousands(tmp_path):
    from twoterm_cli.results.report.tables import occupancy_table

    _, store = _rich_db(tmp_path)
    t = occupancy_table(load_arms(store))
    row = next(r for r in t.rows if r[0] == "Conjunctive")
    assert row[1] == "0.020%"
    rec = next(r for r in t.records if r["predicate"] == "conjunctive")
    assert (rec["active_steps"], rec["steps"]) == (1, 5000)


def test_an_unfiltered_arm_and_its_occupancy_twin_are_shown_once(tmp_path):
    # A study runs the occupancy experiment's unfiltered arm (offline counts) and a
    # plain unfiltered arm on one bench: the same episodes. The reach and frontier
    # tables show one row for them (the example report once listed each bench twice);
    # the occupancy table still reads the counting arm.
    db, store = _rich_db(tmp_path)
    run = store.start_run("frontier", [])
    plain = store.arm_id(ArmConfig("reach_bench", "scripted"))
    filt = store.arm_id(ArmConfig("reach_bench", "scripted", "conjunctive", 0.02, None, "retreat"))
    for seed in range(10):
        store.record(run, plain, synthetic_record(seed, steps=500, tightest=0.03, success=True))
        store.record(run, filt, synthetic_record(seed, steps=500, tightest=0.03, success=True, interventions=2))
    tables = {t.key: t for t in build_report(load_arms(store), 0.020)}
    assert [r[0] for r in tables["reach"].rows].count("reach_bench") == 1
    assert [r[0] for r in tables["frontier_reach_bench_scripted"].rows].count("No filter") == 1
    assert tables["occupancy"].rows
    out = tmp_path / "rep"
    assert CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(out)]).exit_code == 0
    assert (out / "reach.md").read_text().count("| reach_bench |") == 1


def test_refined_margins_are_marked_in_tables_and_figure(tmp_path):
    _, store = _rich_db(tmp_path)
    arms = load_arms(store, workcell=WC)
    assert {a.config.margin_m for a in arms if a.refined} == {0.015}
    t = next(t for t in build_report(arms, 0.020) if t.key.startswith("frontier_"))
    assert ["Conjunctive", "15*"] == next(r for r in t.rows if r[1].startswith("15"))[:2]
    assert any("refinement" in n for n in t.notes)
    assert [r["refined"] for r in t.records if r["margin_mm"] == 15.0] == [True]
    ax = frontier_figure({WC: arms}, 0.020).axes[0]
    assert "15 mm*" in [x.get_text() for x in ax.texts]
    # The margin-less contact monitor is no frontier series; it has the off-frontier dot chart.
    assert "Contact monitor" not in frontier_series(arms, 0.020)
    assert [a.config.predicate for a in off_frontier_arms(arms)] == ["contact"]
    assert any("refined" in x.get_text() for x in ax.get_legend().get_texts())


class _Page(__import__("html.parser").parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.tables, self.captions, self.refs, self._cap = [], [], [], [], False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag == "table":
            self.tables.append(a.get("id"))
        if tag == "figcaption":
            self._cap = True
            self.captions.append("")
        for k in ("src", "href"):
            if k in a and tag != "img":
                self.refs.append(a[k])

    def handle_endtag(self, tag):
        if tag == "figcaption":
            self._cap = False

    def handle_data(self, data):
        if self._cap:
            self.captions[-1] += data


def test_html_report_is_one_self_contained_page(tmp_path):
    import base64

    db, store = _rich_db(tmp_path)
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "index.html" in r.output
    text = (out / "index.html").read_text()
    page = _Page()
    page.feed(text)
    keys = [t.key for t in build_report(load_arms(store), 0.020, None)]
    assert {"reach", "occupancy", "frontier_frontier_bench_scripted", "fallback_frontier_bench_scripted",
            "noise_frontier_bench_scripted"} <= set(keys)
    # The paper's claims checked come first (one table per policy group), then every table, in order; provenance last.
    # Between them and provenance, the episode tables: one per arm with episodes (tests/test_report_drill.py).
    episodes = [t for t in page.tables if t.startswith("episodes-")]
    assert page.tables == (["table-claims_scripted"] + [f"table-{k}" for k in keys] + episodes + ["table-provenance"])
    assert episodes == [f"episodes-{a.id}" for a in load_arms(store) if a.n or a.errors]
    # Every image is embedded, and is a PNG; nothing refers to a network.
    assert page.imgs and all(s.startswith("data:image/png;base64,") for s in page.imgs)
    assert all(base64.b64decode(s.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n" for s in page.imgs)
    assert "http://" not in text and "https://" not in text and "<script" not in text and "<link" not in text
    assert all(ref.startswith("#") for ref in page.refs)
    # One figure per kind: frontier, clearances (reach and frontier), arms off the frontier (the contact monitor),
    # fallback, sensing, occupancy.
    assert len(page.imgs) == 7
    # Captions carry the context; the frontier one says a seed was dropped for a simulation error.
    front = next(c for c in page.captions if c.startswith("Safety-utility frontier"))
    for part in ("workcell: frontier_bench", "policy: scripted", "hazard allowance: 20 mm", "matched episodes: 10",
                 "1 seed(s) dropped: simulation error"):
        assert part in front
    # Per-table files and PNG/PDF figures are written too.
    names = {p.name for p in out.iterdir()}
    assert {"frontier_figure_frontier_bench_scripted.pdf", "fallback_figure_frontier_bench_scripted.pdf", "arms_figure_frontier_bench_scripted.png",
            "noise_figure_frontier_bench_scripted.png", "occupancy_figure.png", "clearance_reach.png"} <= names
    assert {f"{k}.{s}" for k in keys for s in ("md", "csv", "tex")} <= names


def test_figure_arm_selection(tmp_path):
    from twoterm_cli.results.report.files import ArmSelection

    _, store = _rich_db(tmp_path)
    arms = load_arms(store, workcell=WC)
    keep = ArmSelection.parse(None, "two-site").apply(arms)
    assert not any(a.config.predicate == "two_site" for a in keep) and any(not a.config.filtered for a in keep)
    only = ArmSelection.parse(str(arms[1].id), None).apply(arms)
    assert [a.id for a in only if a.config.filtered] == [arms[1].id]
    assert not any(not a.config.filtered for a in ArmSelection.parse(None, "none").apply(arms))
    r = CliRunner().invoke(app, ["report", "--db", str(tmp_path / "rich.db"), "--exclude", "twosite-ish"])
    assert r.exit_code == 2 and "--exclude 'twosite-ish'" in r.output


def test_report_run_keeps_the_baseline_an_earlier_run_stored(tmp_path):
    db = tmp_path / "runs.db"
    store = open_store(db)
    first = store.start_run("frontier", [])
    base = store.arm_id(ArmConfig(WC, "scripted"))
    conj = store.arm_id(ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat"))
    for seed in range(10):
        store.record(first, base, synthetic_record(seed, steps=20, tightest=0.015 if seed < 6 else 0.04))
        store.record(first, conj, synthetic_record(seed, steps=20, tightest=0.04))
    # The second run reuses the stored unfiltered arm: it records episodes for its two-site arm only.
    second = store.start_run("frontier", [])
    two = store.arm_id(ArmConfig(WC, "scripted", "two_site", 0.01, None, "retreat"))
    for seed in range(10):
        store.record(second, two, synthetic_record(seed, steps=20, tightest=0.015 if seed < 1 else 0.04))
    # An unfiltered arm of another trunk (another policy) is no baseline of run 2's arms.
    other = store.arm_id(ArmConfig(WC, "scripted_arc"))
    store.record(first, other, synthetic_record(0, steps=20))
    arms = load_arms(store, run=second)
    assert sorted(a.id for a in arms) == sorted([base, two])
    (t,) = [t for t in build_report(arms, 0.020) if t.key.startswith("frontier_")]
    row = next(r for r in t.rows if r[0] == "Two-site")
    assert row[t.columns.index("p hazard (b/c)")] == f"{mcnemar_exact(5, 0):.3f} (5/0)"  # hazard 6/10 unfiltered vs 1/10
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--run", str(second)], env={"COLUMNS": "250"})
    assert r.exit_code == 0 and "No filter" in r.output and "(5/0)" in r.output


def test_power_note_and_mdd_cells():
    from twoterm_cli.results.report.compare import mdd, pairs_needed_for, power_note

    need = pairs_needed_for(0.1)
    assert power_note(need) is None and "too few" in power_note(need - 1)
    assert mdd(192, 0) is None
    assert mdd(192, 40) == pytest.approx(min_detectable_difference(192, 40 / 192))
