"""Study protocols: validation of the whole file, the paper's protocol, a small study end to end into a report."""

import json
import sqlite3
import textwrap
import tomllib

import pytest
from typer.testing import CliRunner

from twoterm_cli._resources import protocols_dir
from twoterm_cli.cli import app
from twoterm_cli.running.experiments import ProtocolError, Settings, estimate, load_protocol, plan_study

SMALL = textwrap.dedent(
    """
    name = "small"
    episodes = 2

    [[experiment]]
    name = "frontier"
    kind = "frontier"
    workcells = ["{wc}"]
    predicate = "conjunctive"
    margins_mm = [10, 20]

    [[experiment]]
    name = "fallbacks"
    kind = "fallback"
    workcells = ["{wc}"]
    predicate = "conjunctive"
    margin_mm = 20
    fallbacks = ["hold", "retreat"]
    """
)


@pytest.fixture(scope="module")
def short_wc(tmp_path_factory):
    from twoterm_cli._resources import workcells_dir

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    p = tmp_path_factory.mktemp("wc") / "short.toml"
    p.write_text(text.replace('name = "frontier_bench"', 'name = "short"').replace("max_steps = 300", "max_steps = 30"))
    return str(p)


def _write(tmp_path, text, name="p.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_small_protocol_plans_with_shared_arms(tmp_path, short_wc):
    proto = load_protocol(_write(tmp_path, SMALL.format(wc=short_wc)))
    assert [e.name for e in proto.experiments] == ["frontier", "fallbacks"] and proto.experiments[0].episodes == 2
    plan = plan_study(proto, Settings(workcells=("frontier_bench",), workers=1))
    # frontier: none, conj 10, conj 20 (retreat); fallback: none, conj 20 hold, conj 20 retreat.
    assert len(plan.arms) == 4 and plan.episodes == 8
    shared = {(a.predicate, a.fallback) for a in plan.shared_arms()}
    assert shared == {("none", None), ("conjunctive", "retreat")}
    assert plan_study(proto, Settings(workcells=("x",), workers=1), episodes=5).episodes == 20


@pytest.mark.parametrize("change,where", [
    (lambda t: t + "\ncolour = 'red'\n", "colour: unknown field"),
    (lambda t: t.replace('kind = "frontier"', 'kind = "fronteir"'), "did you mean 'frontier'"),
    (lambda t: t.replace('margins_mm = [10, 20]', 'margins_mm = "10,20"'), "experiment[0] (frontier).margins_mm: invalid value"),
    (lambda t: t.replace('margins_mm = [10, 20]\n', ''), "experiment[0] (frontier).margins_mm: missing"),
    (lambda t: t.replace('margin_mm = 20', 'margin_mm = 20\nfloors_mm = [5]'), "experiment[1] (fallbacks).floors_mm: unknown field"),
    (lambda t: t.replace('name = "fallbacks"', 'name = "frontier"'), "two experiments are named 'frontier'"),
    (lambda t: t.replace('episodes = 2', 'episodes = 0'), "episodes: must be an integer >= 1"),
])
def test_each_invalid_field_is_named(tmp_path, short_wc, change, where):
    with pytest.raises(ProtocolError) as e:
        load_protocol(_write(tmp_path, change(SMALL.format(wc=short_wc))))
    assert where in str(e.value) and "p.toml" in str(e.value), str(e.value)


def test_every_problem_at_once_and_plan_time_errors_name_the_experiment(tmp_path, short_wc):
    bad = SMALL.format(wc=short_wc).replace('kind = "frontier"', 'kind = "frontiers"').replace("margin_mm = 20", "margin_mm = 'x'")
    with pytest.raises(ProtocolError, match="2 problems"):
        load_protocol(_write(tmp_path, bad))
    wrong = SMALL.format(wc=short_wc).replace('predicate = "conjunctive"\nmargins_mm', 'predicate = "conjuntive"\nmargins_mm')
    proto = load_protocol(_write(tmp_path, wrong))
    with pytest.raises(ProtocolError, match="experiment 'frontier' \\(frontier\\).*did you mean 'conjunctive'"):
        plan_study(proto, Settings(workcells=("x",), workers=1))
    missing = SMALL.format(wc="no_such_bench")
    with pytest.raises(ProtocolError, match="(?s)2 problems.*no_such_bench"):
        plan_study(load_protocol(_write(tmp_path, missing)), Settings(workcells=("x",), workers=1))
    with pytest.raises(ProtocolError, match="not valid TOML"):
        load_protocol(_write(tmp_path, "name = "))
    with pytest.raises(ProtocolError, match="did you mean 'paper'"):
        load_protocol("papr")


def test_paper_protocol_covers_every_table_and_figure():
    r = CliRunner().invoke(app, ["study", "paper", "--dry-run", "--no-estimate"], env={"COLUMNS": "400"})
    assert r.exit_code == 0, r.output
    data = tomllib.loads((protocols_dir() / "paper.toml").read_text())
    for e in data["experiment"]:
        assert e["name"] in r.output and e["title"][:40] in r.output
    titles = " ".join(e["title"] for e in data["experiment"])
    # The paper's tables and figures (Experiments section).
    for what in ("hazard reachability", "excess-region occupancy", "geometric baselines", "contact monitor",
                 "safety-utility frontiers", "fallback strategies", "boundary behaviour", "narrower terminal pair",
                 "second policy", "carried objects", "standing errors", "held-out", "multi-module"):
        assert what in titles, what
    assert "shared between experiments" in r.output


def test_small_study_end_to_end_into_a_report(tmp_path, short_wc, monkeypatch):
    from _figure_db import checked_save

    figures: list[str] = []
    checked_save(monkeypatch, figures)  # every figure of this real run: no text over text, data inside the axes
    proto = _write(tmp_path, SMALL.format(wc=short_wc))
    db, out = tmp_path / "s.db", tmp_path / "rep"
    args = ["study", proto, "--db", str(db), "--out", str(out), "-j", "1", "-q"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    c = sqlite3.connect(db)
    assert c.execute("SELECT COUNT(*) FROM arms").fetchone()[0] == 4
    assert c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 8  # the shared arms ran once
    assert c.execute("SELECT command, status FROM runs").fetchall() == [("study", "finished")]
    names = {p.name for p in out.iterdir()}
    assert any(n.startswith("frontier_short") and n.endswith(".md") for n in names)
    assert any(n.startswith("fallback_short") for n in names) and any(n.startswith("frontier_figure_short") for n in names)
    assert "index.html" in names  # the one-page report (tests/test_report.py checks its content)
    assert any(f.startswith("frontier_figure_short") for f in figures) and any(f.startswith("fallback_figure") for f in figures)
    # The study ends with the paper's claims checked, and the page opens with them.
    assert "The paper's claims checked on this database (scripted policies)" in r.output
    assert r.output.rindex("claims checked") > r.output.rindex("Predicate-margin frontier")
    html = (out / "index.html").read_text()
    assert html.index('<table id="table-') == html.index('<table id="table-claims_scripted"')  # the first section
    assert "claims_scripted.csv" in names
    prov = json.loads((out / "provenance.json").read_text())  # what computed the episodes (tests/test_compare.py)
    assert prov["same_build"] and prov["runs"][0]["id"] == 1 and prov["runs"][0]["episodes"] == 8
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0 and "0 episodes added" in r.output
    # Bad input exits 2 before anything is written.
    r = CliRunner().invoke(app, ["study", str(tmp_path / "nope.toml"), "--db", str(tmp_path / "n.db")])
    assert r.exit_code == 2 and "unknown protocol" in r.output and not (tmp_path / "n.db").exists()


def test_estimate_times_a_sample(tmp_path, short_wc):
    plan = plan_study(load_protocol(_write(tmp_path, SMALL.format(wc=short_wc))), Settings(workcells=("x",), workers=2))
    est = estimate(plan, samples=1)
    assert est.sample_arm_episodes == 4 and est.per_arm_episode_s > 0
    assert est.seconds == pytest.approx(est.per_arm_episode_s * plan.episodes / 2)


def test_paper_protocol_runs_the_composite_sweep_and_held_out_search():
    plan = plan_study(load_protocol("paper"), Settings(workcells=("x",), workers=1), episodes=2)
    comp = {(a.margin_m, a.floor_m) for a in plan.arms if a.workcell == "frontier_bench" and a.predicate == "composite"
            and a.fallback == "retreat" and a.noise_kind == "none"}
    # The sweep's endpoints: no floor (= conjunctive) and floor = margin (= two-site), at every span margin.
    for m in (0.01, 0.02, 0.03):
        assert (m, None) in comp and (m, m) in comp
    assert (0.01, 0.02) not in comp  # a floor above the margin is no arm
    search = {(a.predicate, a.margin_m) for a in plan.arms if a.workcell == "held_out_layout" and a.fallback == "sampled_search"}
    assert {("conjunctive", 0.03), ("two_site", 0.01), ("composite", 0.03)} <= search


def test_a_floor_list_takes_none_and_nothing_else(tmp_path, short_wc):
    text = SMALL.format(wc=short_wc).replace('predicate = "conjunctive"\nmargins_mm = [10, 20]',
                                             'predicate = "composite"\nmargins_mm = [10, 20]\nfloors_mm = ["none", 5]')
    assert 'floors_mm = ["none", 5]' in text
    plan = plan_study(load_protocol(_write(tmp_path, text)), Settings(workcells=("x",), workers=1))
    assert {a.floor_m for a in plan.arms if a.predicate == "composite"} == {None, 0.005}
    with pytest.raises(ProtocolError, match="floors_mm"):
        load_protocol(_write(tmp_path, text.replace('"none"', '"nada"')))
