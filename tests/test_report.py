"""Statistics and reports on a synthetic database with known counts."""

import csv
import io

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.report import build_report, load_arms
from twoterm_cli.report.figure import frontier_figure, frontier_series
from twoterm_cli.report.render import to_csv, to_latex, to_markdown
from twoterm_cli.report.tables import arms_table, fallback_tables
from twoterm_cli.stats import mcnemar_exact, paired, wilson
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
    assert "| Conjunctive | 20 | -- | retreat | 0.400 | 0.100 | 10.0% |" in md
    rows = list(csv.reader(io.StringIO(to_csv(t))))
    assert rows[0][:3] == ["Predicate", "Margin mm", "Floor mm"]
    assert ["Two-site", "10", "--", "retreat", "0.600", "0.200", "10.0%"] == rows[3][:7]
    tex = to_latex(t)
    assert "\\toprule" in tex and "Conjunctive & 20 & -- & retreat & 0.400 & 0.100 & 10.0\\% &" in tex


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
    assert set(series) == {"No filter", "Conjunctive (retreat)", "Conjunctive (hold)", "Two-site"}
    assert [(p["x"], p["y"], p["label"]) for p in series["Two-site"]] == [(pytest.approx(0.2), pytest.approx(0.6), "10")]
    fig = frontier_figure({WC: arms}, 0.020)
    ax = fig.axes[0]
    lines = {l.get_gid(): l for l in ax.get_lines() if l.get_gid()}
    assert set(lines) == set(series)
    assert list(lines["Conjunctive (retreat)"].get_xdata()) == [pytest.approx(0.1)]
    assert list(lines["No filter"].get_ydata()) == [pytest.approx(0.5)]
    texts = sorted(t.get_text() for t in ax.texts)
    assert texts == ["10", "20", "20"]


def test_report_command_writes_files(synthetic_db, tmp_path):
    db, _ = synthetic_db
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(out), "--allowance", "40"])
    assert r.exit_code == 0, r.output
    assert "hazard allowance: 40 mm" in r.output
    names = {p.name for p in out.iterdir()}
    assert {"reach.md", "reach.csv", "reach.tex", "frontier.png", "frontier.pdf"} <= names
    assert any(n.startswith("fallback_") and n.endswith(".tex") for n in names)
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--workcell", "nope"])
    assert r.exit_code == 2 and "no finished episodes" in r.output
    r = CliRunner().invoke(app, ["report", "--db", str(tmp_path / "none.db")])
    assert r.exit_code == 2 and "no database" in r.output


def test_build_report_tables(synthetic_db):
    _, store = synthetic_db
    keys = [t.key for t in build_report(load_arms(store), 0.020)]
    assert keys[0] == "reach" and any(k.startswith("frontier_") for k in keys) and any(k.startswith("fallback_") for k in keys)
