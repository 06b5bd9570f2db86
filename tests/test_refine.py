"""Margin refinement: bisect where the hazard rate changes most, stop when resolved to one episode."""

from dataclasses import replace

import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.running.experiments import next_refinement
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

SPEC = {"name": "w"}


def _arm(margin):
    return ArmConfig("w", "scripted", "two_site", margin, None, "retreat", workcell_spec=SPEC)


def _store(tmp_path, rates):
    """A store with one two-site arm per margin, whose hazard rate at 20 mm over seeds 0..19 is given."""
    store = open_store(tmp_path / "r.db")
    run = store.start_run("t", [])
    arms = []
    for margin, hazards in rates.items():
        a = _arm(margin)
        aid = store.arm_id(a)
        for seed in range(20):
            store.record(run, aid, synthetic_record(seed, steps=5, tightest=0.010 if seed < hazards else 0.060))
        arms.append(a)
    return store, arms


def test_bisects_the_interval_with_the_largest_hazard_change(tmp_path):
    store, arms = _store(tmp_path, {0.005: 12, 0.010: 10, 0.030: 1})
    r = next_refinement(store, arms, range(20), 0.020)
    assert r.between_m == (0.010, 0.030) and r.arm.margin_m == pytest.approx(0.020)
    assert r.rates == (pytest.approx(0.5), pytest.approx(0.05))
    assert r.arm == replace(arms[1], margin_m=r.arm.margin_m)  # every other setting kept: same series, same seeds


def test_resolved_frontier_adds_nothing(tmp_path):
    store, arms = _store(tmp_path, {0.005: 3, 0.010: 2, 0.020: 2, 0.030: 1})
    assert next_refinement(store, arms, range(20), 0.020) is None  # neighbours differ by at most one episode in 20


def test_margins_too_close_are_not_split(tmp_path):
    store, arms = _store(tmp_path, {0.0100: 15, 0.0105: 0})
    assert next_refinement(store, arms, range(20), 0.020) is None


def test_refine_runs_new_margins_end_to_end(tmp_path):
    import sqlite3

    from typer.testing import CliRunner

    from twoterm_cli._resources import workcells_dir
    from twoterm_cli.cli import app

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    wc = tmp_path / "short.toml"
    wc.write_text(text.replace('name = "frontier_bench"', 'name = "short"').replace("max_steps = 300", "max_steps = 160"))
    db = tmp_path / "f.db"
    # At a 100 mm allowance every transport over the module is a hazard unless the filter keeps
    # 120 mm: the rates at 1 and 120 mm are 1 and 0, so one margin goes between them.
    args = ["frontier", "-p", "conjunctive", "--margins", "1,120", "-n", 3, "-j", 2, "--db", db, "-w", wc,
            "--allowance", 100, "--refine", 1, "-q"]
    r = CliRunner().invoke(app, [str(x) for x in args])
    assert r.exit_code == 0, r.output
    assert "refined: conjunctive, 60.5 mm" in r.output and "whose hazard rates were 1.000 and 0.000" in r.output
    c = sqlite3.connect(db)
    assert [x for (x,) in c.execute("SELECT command FROM runs ORDER BY id")] == ["frontier", "refine"]
    assert sorted(m for (m,) in c.execute("SELECT margin_m FROM arms WHERE predicate = 'conjunctive'")) == [0.001, 0.0605, 0.12]
    # The refined arm ran on the same seeds.
    seeds = c.execute("SELECT GROUP_CONCAT(seed) FROM (SELECT e.seed FROM episodes e JOIN arms a ON a.id = e.arm_id"
                      " WHERE a.margin_m = 0.0605 ORDER BY e.seed)").fetchone()[0]
    assert seeds == "0,1,2"
