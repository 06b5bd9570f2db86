"""twoterm claims: claims files validated, every verdict reachable, each statistic against an independent computation."""

import dataclasses
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.results.report import load_arms
from twoterm_cli.results.report.claims import ClaimsError, evaluate, load_claims, parse_claims, verdict
from twoterm_cli.results.stats import mcnemar_exact, paired_difference_interval, wilson
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

WC = "frontier_bench"
HZ, SAFE = 0.012, 0.045


def _arm(store, run, cfg, outcomes, interventions=0, no_direction=0, contact=()):
    arm = store.arm_id(cfg)
    for s, (succ, tight) in outcomes.items():
        rec = synthetic_record(s, steps=20, tightest=tight, success=succ, interventions=interventions)
        nd = np.zeros(20, dtype=bool)
        nd[:no_direction] = True
        con = np.zeros(20, dtype=bool)
        if s in contact:
            con[10] = True  # the step of the tightest clearance (synthetic_record puts it at steps // 2)
        store.record(run, arm, dataclasses.replace(rec, no_direction=nd if cfg.fallback else None, contact=con))
    return arm


@pytest.fixture
def db(tmp_path):
    """Frontier bench, 40 seeds: unfiltered, conjunctive 20 with retreat, hold and barrier projection."""
    path = tmp_path / "claims.db"
    store = open_store(path)
    run = store.start_run("synthetic", [])
    cfg = lambda p="none", fb=None, **kw: ArmConfig(WC, "scripted", p, 0.02 if p != "none" else None, None, fb, **kw)
    # Unfiltered: success on seeds 0-29, hazard on 0-9, in contact on the even ones among them.
    _arm(store, run, cfg(), {s: (s < 30, HZ if s < 10 else SAFE) for s in range(40)}, contact={0, 2, 4, 6, 8})
    _arm(store, run, cfg("conjunctive", "retreat", fallback_params={"min_speed": 0.3}),
         {s: (s < 28, HZ if s == 0 else SAFE) for s in range(40)}, interventions=2)
    _arm(store, run, cfg("conjunctive", "hold", fallback_params={}), {s: (s < 10, HZ if s < 2 else SAFE) for s in range(40)},
         interventions=8)
    _arm(store, run, cfg("conjunctive", "barrier_projection", fallback_params={"alpha": 0.5, "iterations": 3, "eps": 0.05,
                                                                               "bisections": 2, "target_floor": 0.0001}),
         {s: (s < 29, HZ if s < 6 else SAFE) for s in range(40)}, interventions=4, no_direction=1)
    return path, store


CONJ = 'workcell = "frontier_bench", predicate = "conjunctive", margin_mm = 20'


def _claims(*blocks, source="test.toml"):
    import tomllib

    return parse_claims(tomllib.loads("\n".join(textwrap.dedent(b) for b in blocks)), source)


def _claim(id, statistic, paper, arm, reference=None, outcome=None):
    s = f'[[claim]]\nid = "{id}"\ntext = "t"\nsource = "Sec. X"\nstatistic = "{statistic}"\npaper = {paper}\narm = {{ {arm} }}\n'
    if outcome:
        s += f'outcome = "{outcome}"\n'
    if reference:
        s += f"reference = {{ {reference} }}\n"
    return s


def test_every_verdict_is_reachable(db):
    _, store = db
    hold, ret = f'{CONJ}, fallback = "hold"', f'{CONJ}, fallback = "retreat"'
    # Success: retreat seeds 0-27, hold 0-9: b = 18, c = 0, d = -18/40 = -0.45.
    cs = _claims(_claim("exact", "difference", -0.45, hold, ret, "success"),
                 _claim("bigger", "difference", -0.95, hold, ret, "success"),
                 _claim("opposite", "difference", 0.3, hold, ret, "success"),
                 _claim("missing", "difference", 0.1, f'{CONJ}, fallback = "sampled_search"', ret, "hazard"),
                 _claim("range", "difference", "[-0.5, -0.47]", hold, ret, "success"))
    res = {r.claim.id: r for r in evaluate(cs, load_arms(store))}
    assert {k: r.verdict for k, r in res.items()} == {"exact": "reproduced", "bigger": "same direction", "opposite": "not reproduced",
                                                    "missing": "not run", "range": "reproduced"}
    r = res["exact"]
    assert r.value == pytest.approx(-0.45) and r.interval == pytest.approx(paired_difference_interval(10, 18, 0, 12))
    assert f"McNemar p = {mcnemar_exact(18, 0):.1e} (b/c 18/0), n = 40" == r.test
    assert "no episodes of frontier_bench: conjunctive 20 mm, sampled_search" in res["missing"].test
    assert res["range"].interval[0] < -0.47  # the interval meets the range


def test_verdict_rule():
    assert verdict((0.2, 0.2), (0.1, 0.3), 0.0) == "reproduced"
    assert verdict((0.2, 0.2), (0.25, 0.4), 0.0) == "same direction"
    assert verdict((0.2, 0.2), (-0.1, 0.1), 0.0) == "not reproduced"  # straddles no effect
    assert verdict((-0.3, -0.3), (-0.2, -0.1), 0.0) == "same direction"
    assert verdict((0.0, 0.0), (0.05, 0.2), 0.0) == "not reproduced"  # the paper claims no effect: no direction
    assert verdict((0.5, 0.5), (0.1, 0.2), None) == "not reproduced"  # a rate has no null
    assert verdict((0.3, 0.4), (0.39, 0.5), None) == "reproduced"  # a range meets the interval
    assert verdict((10.0, 10.0), (2.0, 5.0), 1.0) == "same direction"
    # A claimed effect (the paper found it significant) must be established here too: an interval across no effect fails.
    assert verdict((-0.28, -0.28), (-0.5, 0.1), 0.0, effect=True) == "not reproduced"
    assert verdict((-0.28, -0.28), (-0.5, 0.1), 0.0) == "reproduced"  # a claim of no significant effect: consistent
    assert verdict((-0.28, -0.28), (-0.4, -0.2), 0.0, effect=True) == "reproduced"
    assert verdict((-0.28, -0.28), (-0.15, -0.05), 0.0, effect=True) == "same direction"


def test_each_statistic_against_an_independent_computation(db):
    _, store = db
    cs = _claims(_claim("rate", "rate", 0.25, 'workcell = "frontier_bench", predicate = "none"', outcome="hazard"),
                 _claim("free", "contact_free_share", 0.5, 'workcell = "frontier_bench", predicate = "none"'),
                 _claim("nodir", "no_direction_share", 0.25, 'fallback = "barrier_projection"'),
                 _claim("ratio", "intervention_ratio", 4, f'{CONJ}, fallback = "hold"', f'{CONJ}, fallback = "retreat"'),
                 _claim("alpha", "rate", 0.5, f'{CONJ}, fallback = "barrier_projection", fallback_params = {{alpha = 0.9}}',
                        outcome="success"))
    res = {r.claim.id: r for r in evaluate(cs, load_arms(store))}
    assert res["rate"].value == 0.25 and res["rate"].interval == pytest.approx(wilson(10, 40))
    # Hazard on seeds 0-9; contact on the even ones: 5 of the 10 without contact.
    assert res["free"].value == 0.5 and res["free"].interval == pytest.approx(wilson(5, 10))
    # 1 no-direction step of 4 interventions, 40 episodes.
    assert res["nodir"].value == 0.25 and res["nodir"].interval == pytest.approx(wilson(40, 160))
    assert res["nodir"].verdict == "reproduced"
    # Every episode 8 vs 2 interventions in 20 steps: the ratio is 4 on every resample.
    assert res["ratio"].value == pytest.approx(4.0) and res["ratio"].interval == pytest.approx((4.0, 4.0))
    assert res["alpha"].verdict == "not run"  # no arm at alpha 0.9: the default-alpha arm does not stand in


def test_matched_margin_and_ambiguous_selectors(tmp_path):
    store = open_store(tmp_path / "m.db")
    run = store.start_run("synthetic", [])
    for w in ("fixed_bench_72", "fixed_bench_38"):
        _arm(store, run, ArmConfig(w, "scripted", "conjunctive", 0.02, None, "retreat"), {s: (s < 6, HZ if s < 2 else SAFE) for s in range(10)})
        _arm(store, run, ArmConfig(w, "scripted", "gap_box", 0.01, None, "retreat"), {s: (s < 5, HZ if s < 6 else SAFE) for s in range(10)})
        _arm(store, run, ArmConfig(w, "scripted", "gap_box", 0.02, None, "retreat"), {s: (s < 3, HZ if s < 1 else SAFE) for s in range(10)})
    cs = _claims(_claim("gap", "difference", -0.3, 'condition = "fixed", predicate = "gap_box", margin_mm = "matched"',
                        'condition = "fixed", predicate = "conjunctive", margin_mm = 20', "success"),
                 _claim("ambiguous", "rate", 0.3, 'condition = "fixed", predicate = "gap_box"', outcome="success"))
    res = {r.claim.id: r for r in evaluate(cs, load_arms(store))}
    # Conjunctive hazard 0.2 pooled; gap box 10 mm 0.6, 20 mm 0.1: 20 mm is matched; success 6/20 vs 12/20.
    assert res["gap"].value == pytest.approx(-0.3) and "matched margin 20 mm" in res["gap"].test
    assert res["gap"].verdict == "reproduced" and "n = 20" in res["gap"].test
    assert res["ambiguous"].verdict == "not run" and "2 arms match" in res["ambiguous"].test


def test_the_builtin_paper_claims_validate_and_cite_the_paper():
    cs = load_claims("paper")
    assert len(cs.claims) >= 40 and cs.source == "paper (built-in claims)"
    assert all(c.source.startswith("Sec. ") for c in cs.claims)
    ids = {c.id for c in cs.claims}
    for must in ("hold_success_conjunctive", "barrier_hazard_two_site", "search_success_composite", "frontier_two_site_vs_conjunctive_success",
                 "payload_bias_worse", "contact_free_share_fixed", "no_direction_share", "rescored_50mm"):
        assert must in ids
    c = next(c for c in cs.claims if c.id == "no_direction_share")
    assert c.paper == (0.09, 0.09) and c.statistic == "no_direction_share"
    assert next(c for c in cs.claims if c.id == "rescored_50mm").allowance_m == pytest.approx(0.05)


@pytest.mark.parametrize("edit, field", [
    (lambda s: s.replace('statistic = "difference"', 'statistic = "diff"', 1), "claim[0] (a).statistic"),
    (lambda s: s.replace('outcome = "success"\n', "", 1), "claim[0] (a).outcome"),
    (lambda s: s.replace("reference = ", "referenc = ", 1), "claim[0] (a).referenc"),
    (lambda s: s.replace('predicate = "conjunctive"', 'predicate = "conj"', 1), "claim[0] (a).arm.predicate"),
    (lambda s: s.replace("paper = -0.45", 'paper = "big"', 1), "claim[0] (a).paper"),
    (lambda s: s.replace('fallback = "hold"', 'fallback = "hold", fallback_params = {speed = 1}', 1), "claim[0] (a).arm.fallback_params.speed"),
    (lambda s: s.replace("margin_mm = 20", "margin_mm = -1", 1), "claim[0] (a).arm.margin_mm"),
    (lambda s: s + '\n[[claim]]\nid = "a"\ntext = "t"\nsource = "s"\nstatistic = "rate"\noutcome = "hazard"\npaper = 0.1\narm = {}\n',
     "claim[1] (a).id"),
    (lambda s: "colour = 3\n" + s, "colour"),
    (lambda s: s.replace("paper = -0.45", "paper = 0\neffect = true", 1), "claim[0] (a).effect"),
    (lambda s: s.replace("paper = -0.45", "paper = -0.45\neffect = 1", 1), "claim[0] (a).effect"),
])
def test_bad_claims_files_are_refused_naming_the_field(tmp_path, db, edit, field):
    good = _claim("a", "difference", -0.45, f'{CONJ}, fallback = "hold"', f'{CONJ}, fallback = "retreat"', "success")
    path = tmp_path / "bad.toml"
    path.write_text(edit(good))
    with pytest.raises(ClaimsError) as exc:
        load_claims(str(path))
    assert str(exc.value).startswith(f"{path}: {field}:") and "\n" not in str(exc.value)
    r = CliRunner().invoke(app, ["claims", str(path), "--db", str(db[0])])
    assert r.exit_code == 2 and field in r.output and len(r.output.strip().splitlines()) <= 2  # one line (wrapped at most once)


def test_claims_command_prints_every_verdict(tmp_path, db):
    path = tmp_path / "c.toml"
    path.write_text(_claim("exact", "difference", -0.45, f'{CONJ}, fallback = "hold"', f'{CONJ}, fallback = "retreat"', "success")
                    + _claim("missing", "rate", 0.1, f'{CONJ}, fallback = "sampled_search"', outcome="hazard"))
    r = CliRunner().invoke(app, ["claims", str(path), "--db", str(db[0])], env={"COLUMNS": "300"})
    assert r.exit_code == 0, r.output
    assert "reproduced" in r.output and "not run" in r.output and "-0.450 [" in r.output
    r = CliRunner().invoke(app, ["claims", "paper", "--db", str(db[0])], env={"COLUMNS": "300"})
    assert r.exit_code == 0 and "hold_success_conjunctive" in r.output


def test_claims_command_refuses_an_empty_database_and_an_absent_policy_group(tmp_path, db):
    empty = tmp_path / "empty.db"
    open_store(empty)
    r = CliRunner().invoke(app, ["claims", "paper", "--db", str(empty)])
    assert r.exit_code == 2 and "no finished episodes" in r.output
    r = CliRunner().invoke(app, ["claims", "paper", "--db", str(db[0]), "--policy", "bc"])
    assert r.exit_code == 2 and "has scripted" in r.output


@pytest.mark.parametrize("nested", ["x = " + "[" * 5000 + "]" * 5000, "x = " + "[" * 20 + "]" * 20])
def test_a_claims_file_nested_too_deep_is_one_line(tmp_path, nested):
    # Claims files go through the same TOML reading as workcell and study files (RecursionError before).
    path = tmp_path / "deep.toml"
    path.write_text(nested + "\n")
    with pytest.raises(ClaimsError) as exc:
        load_claims(str(path))
    assert str(exc.value).startswith(f"{path}: ") and "nested" in str(exc.value) and "\n" not in str(exc.value)
