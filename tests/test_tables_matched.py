"""Seeds matched per comparison, the frontier table's arms, the forecast table's left-outs, the pilot planner, CSV values.

Every expected number is counted here from the outcomes the synthetic
database was written with, not read back through the report's code.
"""

import csv
import io
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.results.report import build_report, load_arms
from twoterm_cli.results.report.render import to_csv, to_markdown
from twoterm_cli.results.report.tables import fallback_tables, forecast_table
from twoterm_cli.results.stats import mcnemar_exact, paired_difference_interval, sample_size
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

WC = "frontier_bench"
HZ, SAFE = 0.012, 0.045  # a tightest clearance inside / outside the 20 mm allowance


def _arm(store, run, cfg, outcomes, interventions=0):
    """Store one arm's episodes: outcomes is {seed: (success, hazard)}."""
    arm = store.arm_id(cfg)
    for s, (succ, hz) in outcomes.items():
        store.record(run, arm, synthetic_record(s, steps=20, tightest=HZ if hz else SAFE, success=succ,
                                                interventions=interventions))
    return arm


def _counts(ref: dict, arm: dict) -> tuple[int, int, int, int]:
    """Return (n, b, c, both) of two {seed: bool} outcomes on the seeds both have: the comparison by hand."""
    shared = set(ref) & set(arm)
    b = sum(1 for s in shared if ref[s] and not arm[s])
    c = sum(1 for s in shared if arm[s] and not ref[s])
    both = sum(1 for s in shared if ref[s] and arm[s])
    return len(shared), b, c, both


# Arm A: unfiltered; B: conjunctive 20 mm; C: conjunctive 10 mm, which ran only seeds 0-5.
A_OUT = {s: (s % 2 == 0, s < 6) for s in range(16)}
B_OUT = {s: (s < 9, s in (0, 7, 12)) for s in range(16)}
C_OUT = {s: (s < 3, s < 2) for s in range(6)}


def _abc(tmp_path, seeds_ab=16):
    store = open_store(tmp_path / "abc.db")
    run = store.start_run("synthetic", [])
    cfg = lambda p=None, m=None: ArmConfig(WC, "scripted", p or "none", m, None, "retreat" if p else None)
    a = _arm(store, run, cfg(), {s: v for s, v in A_OUT.items() if s < seeds_ab})
    b = _arm(store, run, cfg("conjunctive", 0.02), {s: v for s, v in B_OUT.items() if s < seeds_ab}, 2)
    c = _arm(store, run, cfg("conjunctive", 0.01), C_OUT, 1)
    return store, run, (a, b, c)


def _frontier(store):
    return next(t for t in build_report(load_arms(store), 0.020) if t.key == f"frontier_{WC}_scripted")


def test_each_comparison_uses_every_seed_its_two_arms_share(tmp_path):
    store, _, _ = _abc(tmp_path)
    t = _frontier(store)
    rows = {r[1]: r for r in t.rows}  # by margin cell
    col = t.columns.index
    hz = {k: {s: v[1] for s, v in out.items()} for k, out in (("A", A_OUT), ("B", B_OUT), ("C", C_OUT))}
    su = {k: {s: v[0] for s, v in out.items()} for k, out in (("A", A_OUT), ("B", B_OUT), ("C", C_OUT))}
    # B against A: all 16 shared seeds, although C ran only 6 (the table once fell back to those 6).
    n, b, c, both = _counts(hz["A"], hz["B"])
    assert (n, b, c) == (16, 5, 2)
    assert rows["20"][col("n")] == "16"
    assert rows["20"][col("p hazard (b/c)")] == f"{mcnemar_exact(b, c):.3f} ({b}/{c})"
    lo, hi = paired_difference_interval(both, b, c, n - both - b - c)
    assert rows["20"][col("d hazard [95% CI]")] == f"{(c - b) / n:+.3f} [{lo:+.3f}, {hi:+.3f}]"
    assert rows["20"][col("Hazard")] == f"{3 / 16:.3f}"
    n, b, c, _ = _counts(su["A"], su["B"])
    assert rows["20"][col("p success (b/c)")] == f"{mcnemar_exact(b, c):.3f} ({b}/{c})"
    # C against A: its 6 seeds; its rates on them.
    n, b, c, _ = _counts(hz["A"], hz["C"])
    assert (n, b, c) == (6, 4, 0) and rows["10"][col("n")] == "6"
    assert rows["10"][col("p hazard (b/c)")] == f"{mcnemar_exact(4, 0):.3f} (4/0)"
    assert rows["10"][col("Hazard")] == f"{2 / 6:.3f}"
    # A, the reference: every seed some comparison uses (all 16).
    assert rows["--"][col("n")] == "16" and rows["--"][col("Hazard")] == f"{6 / 16:.3f}"
    assert t.title.endswith("(n = 6 to 16)") and "matched episodes: 6 to 16" in t.notes
    recs = {r["margin_mm"]: r for r in csv.DictReader(io.StringIO(to_csv(t)))}
    assert (recs["20.0"]["n"], recs["20.0"]["n_hazard"], recs["10.0"]["n"], recs["10.0"]["n_success"]) == ("16", "16", "6", "6")
    assert not any("left out" in x for x in t.notes)  # every episode is in some comparison


def test_extending_two_arms_gives_their_comparison_all_the_shared_seeds(tmp_path):
    # Seeds 0-5 on every arm first, then A and B extended to 16: A-vs-B goes from 6 pairs to 16; C's stays 6.
    store, run, (a, b, _) = _abc(tmp_path, seeds_ab=6)
    t = _frontier(store)
    assert {r[t.columns.index("n")] for r in t.rows} == {"6"}
    for s in range(6, 16):
        store.record(run, a, synthetic_record(s, steps=20, tightest=HZ if A_OUT[s][1] else SAFE, success=A_OUT[s][0]))
        store.record(run, b, synthetic_record(s, steps=20, tightest=HZ if B_OUT[s][1] else SAFE, success=B_OUT[s][0],
                                              interventions=2))
    t = _frontier(store)
    rec = {r["margin_mm"]: r for r in csv.DictReader(io.StringIO(to_csv(t)))}
    assert rec["20.0"]["n_hazard"] == "16" and rec["10.0"]["n_hazard"] == "6"
    assert (int(rec["20.0"]["b_hazard"]), int(rec["20.0"]["c_hazard"])) == (5, 2)


def test_fallback_rows_pair_with_retreat_and_with_no_filter_separately(tmp_path):
    store = open_store(tmp_path / "fb.db")
    run = store.start_run("synthetic", [])
    cfg = lambda f=None: ArmConfig(WC, "scripted", "conjunctive" if f else "none", 0.02 if f else None, None, f)
    none = {s: (s % 3 != 0, s < 5) for s in range(12)}
    ret = {s: (s < 7, s == 0) for s in range(12)}
    hold = {s: (s < 2, s in (0, 3)) for s in range(8)}  # only 8 seeds
    _arm(store, run, cfg(), none)
    _arm(store, run, cfg("retreat"), ret, 2)
    _arm(store, run, cfg("hold"), hold, 4)
    (t,) = fallback_tables(load_arms(store), 0.020)
    row = next(r for r in t.rows if r[1] == "hold")
    col = t.columns.index
    n, b, c, _ = _counts({s: v[0] for s, v in ret.items()}, {s: v[0] for s, v in hold.items()})
    assert (n, b, c) == (8, 5, 0) and row[col("n")] == "8"
    assert row[col("p success vs retreat (b/c)")] == f"{mcnemar_exact(5, 0):.3f} (5/0)"
    # Hold against no filter: its 8 seeds too (the hazard seeds of no filter among them: 0-4; hold's: 0, 3).
    assert row[col("p hazard vs none (b/c)")] == f"{mcnemar_exact(3, 0):.3f} (3/0)"
    rrow = next(r for r in t.rows if r[1] == "retreat")
    assert rrow[col("n")] == "12"  # retreat's row: every seed it shares with no filter, not hold's 8
    assert rrow[col("p hazard vs none (b/c)")] == f"{mcnemar_exact(4, 0):.3f} (4/0)"


def test_the_frontier_table_leaves_fallback_comparison_arms_to_the_fallback_table(tmp_path):
    # A study's frontier sweep (retreat at 10, 20, 30 mm) and its fallback experiment at 20 mm (hold, barrier projection):
    # the committed docs/paper_report had the fallback rows spliced into the frontier table.
    store = open_store(tmp_path / "study.db")
    run = store.start_run("synthetic", [])
    cfg = lambda m=None, f=None: ArmConfig(WC, "scripted", "conjunctive" if f else "none", m, None, f)
    out = {s: (s < 4, s < 2) for s in range(8)}
    _arm(store, run, cfg(), out)
    for m in (0.01, 0.02, 0.03):
        _arm(store, run, cfg(m, "retreat"), out, 1)
    _arm(store, run, cfg(0.02, "hold"), out, 1)
    _arm(store, run, cfg(0.02, "barrier_projection"), out, 1)
    tables = {t.key: t for t in build_report(load_arms(store), 0.020)}
    front, fb = tables[f"frontier_{WC}_scripted"], tables[f"fallback_{WC}_scripted"]
    assert [r[3] for r in front.rows] == ["--", "retreat", "retreat", "retreat"]
    assert any("2 fallback-comparison arm(s)" in n and "hold" in n for n in front.notes)
    assert {r[1] for r in fb.rows} >= {"hold", "retreat"} and any(r[1].startswith("barrier projection") for r in fb.rows)
    # A frontier run with another fallback (hold swept over margins, no retreat): that is the frontier.
    store2 = open_store(tmp_path / "hold.db")
    run2 = store2.start_run("synthetic", [])
    _arm(store2, run2, cfg(), out)
    for m in (0.01, 0.02):
        _arm(store2, run2, cfg(m, "hold"), out, 1)
    front2 = next(t for t in build_report(load_arms(store2), 0.020) if t.key.startswith("frontier_"))
    assert [r[3] for r in front2.rows] == ["--", "hold", "hold"]


def test_the_forecast_table_counts_the_episodes_it_leaves_out(tmp_path):
    store = open_store(tmp_path / "fc.db")
    run = store.start_run("synthetic", [])
    arm = store.arm_id(ArmConfig(WC, "scripted"))
    for s in range(6):  # seeds 0-3 carried (a forecast error), 4-5 never carried
        rec = synthetic_record(s, steps=20)
        if s < 4:
            rec = replace(rec, forecast_err_median_m=0.001 * (s + 1), forecast_err_p90_m=0.002 * (s + 1))
        store.record(run, arm, rec)
    store.record(run, arm, replace(synthetic_record(6, steps=20), status="error", error="MuJoCo went unstable", success=None))
    t = forecast_table(load_arms(store))
    (row,) = t.rows
    assert row[:5] == [WC, "scripted", "4", "2", "1"]
    assert row[5] == f"{2.5:.2f}"  # median of 1, 2, 3, 4 mm
    assert any("never carried" in n for n in t.notes)
    assert "left out in all: 2 episode(s) not carried, 1 simulation error(s)" in t.notes
    (rec,) = csv.DictReader(io.StringIO(to_csv(t)))
    assert (rec["n"], rec["not_carried"], rec["errors"]) == ("4", "2", "1")


def test_csv_wilson_bounds_are_exact_at_k_0_and_n_and_mdd_none_differs_from_not_applicable(tmp_path):
    store = open_store(tmp_path / "w.db")
    run = store.start_run("synthetic", [])
    cfg = lambda p=None: ArmConfig(WC, "scripted", p or "none", 0.02 if p else None, None, "retreat" if p else None)
    _arm(store, run, cfg(), {s: (True, False) for s in range(6)})  # success 6/6, hazard 0/6
    _arm(store, run, cfg("conjunctive"), {s: (True, False) for s in range(6)}, 1)  # identical: b = c = 0
    t = _frontier(store)
    recs = list(csv.DictReader(io.StringIO(to_csv(t))))
    for r in recs:
        assert r["hazard_lo"] == "0.0" and r["success_hi"] == "1.0"
        assert float(r["hazard_hi"]) < 1 and float(r["success_lo"]) > 0
    base, conj = recs
    assert base["mdd_hazard"] == "" and base["p_hazard"] == ""  # no comparison on the reference's row: not applicable
    assert conj["mdd_hazard"] == "none" and conj["n_hazard"] == "6"  # compared, and nothing detectable on these pairs
    row = next(r for r in t.rows if r[0] == "Conjunctive")
    assert row[t.columns.index("MDD hazard")] == "none"
    assert next(r for r in t.rows if r[0] == "No filter")[t.columns.index("MDD hazard")] == "--"


def test_every_comparison_everywhere_has_the_paired_difference(tmp_path):
    # Frontier, fallback, composite sweep and predicate tables from one database: each p column is followed by its MDD and
    # d [95% CI] columns, in the display, the CSV and the HTML page.
    store = open_store(tmp_path / "all.db")
    run = store.start_run("synthetic", [])
    cfg = lambda p="none", m=None, f=None, fb="retreat": ArmConfig(WC, "scripted", p, m, f, fb if p != "none" else None)
    _arm(store, run, cfg(), {s: (s < 5, s < 6) for s in range(10)})
    _arm(store, run, cfg("conjunctive", 0.02), {s: (s < 4, s < 2) for s in range(10)}, 1)
    _arm(store, run, cfg("conjunctive", 0.02, fb="hold"), {s: (s < 2, s < 3) for s in range(10)}, 1)
    _arm(store, run, cfg("two_site", 0.02), {s: (s < 3, s == 0) for s in range(10)}, 1)
    for f in (None, 0.005, 0.02):
        _arm(store, run, cfg("composite", 0.02, f), {s: (s < 4, s < 1) for s in range(10)}, 1)
    _arm(store, run, replace(cfg("conjunctive", 0.02), noise_kind="terminal", noise_sigma_m=0.005),
         {s: (s < 4, s < 4) for s in range(8)}, 1)
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "--db", str(tmp_path / "all.db"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    tables = build_report(load_arms(store), 0.020)
    keys = {t.key.split("_")[0] for t in tables}
    assert {"frontier", "fallback", "composite", "predicates", "noise"} <= keys
    page = (out / "index.html").read_text()
    for t in tables:
        ps = [i for i, c in enumerate(t.columns) if c.startswith("p ") and c.endswith("(b/c)")]
        for i in ps:
            assert t.columns[i + 1].startswith("MDD") and t.columns[i + 2].endswith("[95% CI]"), (t.key, t.columns)
        if not ps:
            continue
        assert "n" in t.columns, t.key
        head = next(csv.reader(io.StringIO(to_csv(t))))
        for name in [c[2:] for c in head if c.startswith("p_")]:
            assert {f"n_{name}", f"mdd_{name}", f"d_{name}", f"d_lo_{name}", f"d_hi_{name}"} <= set(head), (t.key, name)
        assert f'id="table-{t.key}"' in page and "[95% CI]" in to_markdown(t)
    assert page.count("[95% CI]</th>") >= sum(c.endswith("[95% CI]") for t in tables for c in t.columns)


@pytest.fixture
def pilot_db(tmp_path):
    store = open_store(tmp_path / "pilot.db")
    run = store.start_run("synthetic", [])
    cfg = lambda p="none", m=None, fb="retreat": ArmConfig(WC, "scripted", p, m, None, fb if p != "none" else None)
    _arm(store, run, cfg(), {s: (s % 2 == 0, s < 10) for s in range(40)})
    _arm(store, run, cfg("conjunctive", 0.02), {s: (s < 18, s in (0, 1, 30)) for s in range(30)}, 2)  # 30 seeds
    _arm(store, run, cfg("conjunctive", 0.03), {s: (s % 2 == 0, s < 10) for s in range(40)}, 2)  # agrees with no filter
    _arm(store, run, ArmConfig("narrow_pair", "scripted"), {s: (True, False) for s in range(100, 104)})  # a second "No filter"
    return tmp_path / "pilot.db"


def test_power_plans_from_a_pilot_of_two_stored_arms(pilot_db):
    r = CliRunner().invoke(app, ["power", "--db", str(pilot_db), "--arms", "1,2", "--difference", "0.2"])
    assert r.exit_code == 0, r.output
    # Hazard at 20 mm on the 30 shared seeds: no filter seeds 0-9, conjunctive 0, 1 and (past seed 29: not shared) none.
    a = {s: s < 10 for s in range(40)}
    b = {s: s in (0, 1, 30) for s in range(30)}
    n, bb, cc, _ = _counts(a, b)
    assert (n, bb, cc) == (30, 8, 0)
    want = sample_size((bb + cc) / n, 0.2)
    lines = r.output.strip().splitlines()
    assert lines[0].startswith("pilot: arm 1 (No filter) vs arm 2 (Conjunctive, 20 mm, retreat), hazard at 20 mm, on 30 "
                               "shared seeds: b = 8, c = 0")
    assert lines[1].startswith(f"{want.n} matched episodes")
    # Success, by label (the labels hold commas); the planner is the plain one at that discordance.
    r = CliRunner().invoke(app, ["power", "--db", str(pilot_db), "--arms", "conjunctive, 20 mm, retreat,Conjunctive, 30 mm, retreat",
                                 "--outcome", "success", "--difference", "0.1"])
    assert r.exit_code == 0, r.output
    n, bb, cc, _ = _counts({s: s < 18 for s in range(30)}, {s: s % 2 == 0 for s in range(40)})
    assert (n, bb, cc) == (30, 9, 6) and "arm 2 (Conjunctive, 20 mm, retreat) vs arm 3" in r.output
    plain = CliRunner().invoke(app, ["power", "--p-discordant", repr((bb + cc) / n), "--difference", "0.1"])
    assert r.output.strip().splitlines()[1].split(" (")[0] == plain.output.strip().split(" (")[0]


@pytest.mark.parametrize("args, needle", [
    (["--arms", "1,9"], "no arm '9' in the database"),
    (["--arms", "2,4"], "share no seed"),
    (["--arms", "1,3"], "no discordant pair on hazard: they agreed on all 40 shared seeds"),
    (["--arms", "1,1"], "names arm 1 twice"),
    (["--arms", "No filter;2"], "names 2 arms"),
    (["--arms", "1"], "--arms must name two arms"),
    ([], "give --p-discordant X, or --arms A,B"),
    (["--arms", "1,2", "--p-discordant", "0.2"], "not both"),
    (["--arms", "1,2", "--difference", "0.5"], "with the pilot's discordance"),
])
def test_power_pilot_errors_are_one_clean_line(pilot_db, args, needle):
    full = ["power", "--db", str(pilot_db), *args]
    if "--difference" not in args:
        full += ["--difference", "0.1"]
    r = CliRunner().invoke(app, full)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and lines[-1].startswith("error: ") and needle in lines[-1], r.output
    assert len([ln for ln in lines if ln.startswith("error:")]) == 1


def test_an_arm_sharing_no_seed_with_its_reference_says_so(tmp_path):
    store, run, _ = _abc(tmp_path)
    _arm(store, run, ArmConfig(WC, "scripted", "conjunctive", 0.03, None, "retreat"), {100: (True, False), 101: (False, True)}, 1)
    t = _frontier(store)
    row = next(r for r in t.rows if r[1] == "30")
    col = t.columns.index
    assert row[col("n")] == "0" and row[col("p hazard (b/c)")] == "no shared seed" and row[col("d hazard [95% CI]")] == "--"
    assert any(n.startswith("2 episode(s) left out: their seed was not run (ok) on the row's reference") for n in t.notes)
    rec = next(r for r in csv.DictReader(io.StringIO(to_csv(t))) if r["margin_mm"] == "30.0")
    assert (rec["n"], rec["n_hazard"], rec["p_hazard"], rec["mdd_hazard"]) == ("0", "0", "", "")
