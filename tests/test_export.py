"""`twoterm export`: per-episode rows against a hand computation from sqlite3; the allowance; CSV and Parquet agree."""

import csv
import io
import sqlite3

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.running.build import fallback_params
from twoterm_cli.cli import app
from twoterm_cli.results.report.export import write_export
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

ARMS = {
    "plain": ArmConfig("frontier_bench", "scripted"),
    "conj": ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat",
                      fallback_params=fallback_params("retreat")),
    "comp": ArmConfig("frontier_bench", "scripted", "composite", 0.03, 0.01, "barrier_projection", noise_kind="terminal",
                      noise_sigma_m=0.005, fallback_params=fallback_params("barrier_projection", alpha=0.25)),
}


def _record(seed: int, modules: int, tightest: float, success: bool, interventions: int):
    rec = synthetic_record(seed, steps=30, modules=modules, tightest=tightest, success=success,
                           interventions=interventions)
    # A few more steps near both terminals, some of them on a second module, so durations differ from 1.
    rec.true_clearance[3, 0] = [tightest + 0.004, tightest + 0.002]
    rec.true_clearance[4, modules - 1] = [tightest + 0.009, 0.001]  # one terminal close, the other not: its pair is at +9 mm
    if modules > 1:
        rec.true_clearance[3, 1] = [tightest + 0.001, tightest]  # the same step on two modules counts once
        rec.true_clearance[25, 1] = [tightest + 0.006, tightest + 0.006]
    return rec


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "x.db"
    store = open_store(str(path))
    run = store.start_run("synthetic", [])
    ids = {k: store.arm_id(c) for k, c in ARMS.items()}
    for k, modules in (("plain", 1), ("conj", 1), ("comp", 2)):
        for seed, tight in ((0, 0.008), (1, 0.015), (2, 0.040)):
            store.record(run, ids[k], _record(seed, modules, tight, success=seed != 1, interventions=0 if k == "plain" else 3 + seed))
    store.record(run, ids["conj"], type(synthetic_record(3)).failed(3, "physics went unstable", 1))
    return path, ids


def _hand(path, allowance_m: float) -> dict[tuple[int, int], dict]:
    """Score every episode straight from the stored rows, in Python: no SQL aggregation."""
    con = sqlite3.connect(path)
    out = {}
    for ep, arm, seed, status, success, steps, interv, tight in con.execute(
            "SELECT id, arm_id, seed, status, success, steps, interventions, tightest_clearance_m FROM episodes"):
        rows = con.execute("SELECT t, module, terminal, true_m FROM step_clearances WHERE episode_id = ?", (ep,)).fetchall()
        pair: dict[tuple[int, int], float] = {}
        for t, m, _j, v in rows:
            pair[(t, m)] = max(pair.get((t, m), -np.inf), v)
        cost = [0] * steps
        for (t, _m), v in pair.items():
            if v <= allowance_m:
                cost[t] = 1
        hits = [t for t, c in enumerate(cost) if c]
        out[(arm, seed)] = {"status": status, "success": None if success is None else bool(success), "steps": steps,
                            "interventions": interv, "tightest_mm": None if tight is None else tight * 1000,
                            "hazard": min(pair.values()) <= allowance_m if pair else False,
                            "hazard_steps": sum(cost), "first": hits[0] if hits else None}
    return out


def _export_csv(db, *args) -> list[dict]:
    path, _ = db
    r = CliRunner().invoke(app, ["export", "--db", str(path), "--quiet", *args], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return list(csv.DictReader(io.StringIO(r.stdout)))


def _b(text):
    return {"true": True, "false": False, "": None}[text]


@pytest.mark.parametrize("allowance_mm", [10.0, 20.0])
def test_rows_equal_a_hand_computation(db, allowance_mm):
    path, ids = db
    hand = _hand(path, allowance_mm / 1000)
    rows = _export_csv(db, "--allowance", str(allowance_mm))
    assert len(rows) == len(hand) == 10
    assert [(int(r["arm_id"]), int(r["seed"])) for r in rows] == sorted(hand)  # arm, then seed
    for r in rows:
        h = hand[(int(r["arm_id"]), int(r["seed"]))]
        assert r["status"] == h["status"] and _b(r["success"]) == h["success"]
        assert int(r["steps"]) == h["steps"] and int(r["interventions"]) == h["interventions"]
        assert float(r["allowance_mm"]) == allowance_mm
        if h["status"] != "ok":
            assert r["hazard"] == r["hazard_steps"] == r["cost_return"] == "" and r["error"] == "physics went unstable"
            continue
        assert float(r["tightest_clearance_mm"]) == pytest.approx(h["tightest_mm"], abs=1e-6)
        assert _b(r["hazard"]) == h["hazard"] == (h["hazard_steps"] > 0)
        assert int(r["hazard_steps"]) == h["hazard_steps"] and float(r["cost_return"]) == h["hazard_steps"]
        assert float(r["hazard_s"]) == pytest.approx(h["hazard_steps"] / 20)
        assert (r["first_hazard_step"] or None) == (None if h["first"] is None else str(h["first"]))
    by_arm = {int(r["arm_id"]): r for r in rows}
    comp, plain = by_arm[ids["comp"]], by_arm[ids["plain"]]
    assert comp["arm_label"] == "Composite, 30 and 10 mm, barrier projection (alpha 0.25), terminal 5 mm"
    assert plain["arm_label"] == "No filter" and plain["predicate"] == "none" and plain["margin_mm"] == ""
    assert (comp["predicate"], comp["margin_mm"], comp["floor_mm"], comp["fallback"]) == ("composite", "30.0", "10.0", "barrier_projection")
    assert comp["fallback_alpha"] == "0.25" and comp["noise_kind"] == "terminal" and comp["noise_sigma_mm"] == "5.0"
    assert by_arm[ids["conj"]]["fallback_min_speed"] == "0.3" and comp["fallback_min_speed"] == ""
    assert comp["policy"] == "scripted" and comp["workcell"] == "frontier_bench" and comp["backend"] == "robosuite"
    assert comp["config_hash"] == ARMS["comp"].config_hash and comp["condition"] == "frontier"


def test_the_allowance_moves_hazard_flags_and_durations(db):
    path, ids = db
    lo = {(r["arm_id"], r["seed"]): r for r in _export_csv(db, "--allowance", "10")}
    hi = {(r["arm_id"], r["seed"]): r for r in _export_csv(db, "--allowance", "50")}
    # Seed 1's tightest pair is 15 mm: no hazard at 10 mm, a hazard at 50 mm.
    k = (str(ids["conj"]), "1")
    assert lo[k]["hazard"] == "false" and lo[k]["hazard_steps"] == "0" and lo[k]["first_hazard_step"] == ""
    assert hi[k]["hazard"] == "true" and int(hi[k]["hazard_steps"]) >= 3
    # Seed 0 (tightest 8 mm): at 10 mm only step 15 (synthetic's tightest) and step 3 (+4 mm = 12 mm, not within).
    k0 = (str(ids["conj"]), "0")
    assert lo[k0]["hazard_steps"] == "1" and lo[k0]["first_hazard_step"] == "15"
    for key, r in lo.items():
        if r["status"] == "ok":
            assert int(hi[key]["hazard_steps"]) >= int(r["hazard_steps"])  # a larger allowance never shortens a hazard


def test_filters_and_bad_input(db, tmp_path):
    path, ids = db
    rows = _export_csv(db, "--arms", f"{ids['plain']},{ids['comp']}")
    assert {int(r["arm_id"]) for r in rows} == {ids["plain"], ids["comp"]}
    assert len(_export_csv(db, "--workcell", "frontier_bench", "--policy", "scripted")) == 10
    assert _export_csv(db, "--workcell", "narrow_pair") == [] and _export_csv(db, "--policy", "bc") == []
    runner = CliRunner()
    for args, message in ((["--allowance", "-1"], "--allowance must be"), (["--format", "xlsx"], "--format must be one of"),
                          (["--format", "parquet"], "needs a file"), (["--arms", "a,b"], "--arms must be arm ids"),
                          (["--out", str(tmp_path / "no" / "x.csv")], "no directory")):
        r = runner.invoke(app, ["export", "--db", str(path), *args])
        assert r.exit_code == 2 and message in r.output, (args, r.output)
    r = runner.invoke(app, ["export", "--db", str(tmp_path / "missing.db")])
    assert r.exit_code == 2 and "no database" in r.output


def test_csv_and_parquet_agree(db, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    path, _ = db
    store = open_store(str(path), readonly=True)
    res_c = write_export(store, 0.02, tmp_path / "e.csv", "csv")
    r = CliRunner().invoke(app, ["export", "--db", str(path), "--out", str(tmp_path / "e.parquet")])  # format by suffix
    assert r.exit_code == 0 and "wrote 10 episodes of 3 arms" in r.output, r.output
    table = pq.read_table(tmp_path / "e.parquet")
    assert table.column_names == res_c.columns and table.num_rows == res_c.rows == 10
    assert str(table.schema.field("hazard").type) == "bool" and str(table.schema.field("margin_mm").type) == "double"
    assert [str(table.schema.field(k).type) for k in ("hazard_steps", "max_steps", "fallback_alpha")] == ["int64", "int64", "double"]
    rows = list(csv.DictReader(open(tmp_path / "e.csv")))
    for k in table.column_names:
        for got, want in zip(table.column(k).to_pylist(), (r[k] for r in rows)):
            if isinstance(got, bool):
                got = "true" if got else "false"
            elif isinstance(got, float):
                assert float(want) == got, k  # every digit
                continue
            assert ("" if got is None else str(got)) == want, k


def test_missing_pyarrow_is_one_line(db, tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **kw):
        if name.split(".")[0] == "pyarrow":
            raise ImportError(name)
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    path, _ = db
    out = tmp_path / "x.parquet"
    r = CliRunner().invoke(app, ["export", "--db", str(path), "--out", str(out)])
    assert r.exit_code == 2 and "pip install 'twoterm[parquet]'" in r.output and not out.exists()


def test_every_column_is_documented(db):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "report.md").read_text()
    section = text.split("## Per-episode export", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`([a-z_]+)`", section))
    path, _ = db
    cols = write_export(open_store(str(path), readonly=True), 0.02, io.StringIO()).columns
    from twoterm_cli.results.report.export import ARM_COLUMN_TYPES, arm_columns

    for i, c in enumerate(ARMS.values()):  # every column an arm has is typed, or a parameter column
        assert all(k in ARM_COLUMN_TYPES or k.startswith(("fallback_", "extra_")) for k in arm_columns(i, c))
    for k in cols:
        prefix = next((p for p in ("fallback_", "extra_") if k.startswith(p)), None)
        assert k in named or (prefix and f"{prefix}<" in section), k


def test_library_refuses_a_bad_allowance_before_writing(db, tmp_path):
    from twoterm_cli.errors import InputError

    path, _ = db
    buf, out = io.StringIO(), tmp_path / "never.csv"
    for bad in (float("nan"), -0.001, True):
        with pytest.raises(InputError, match="allowance"):
            write_export(open_store(str(path), readonly=True), bad, buf)
        with pytest.raises(InputError, match="allowance"):
            write_export(open_store(str(path), readonly=True), bad, out)
    assert buf.getvalue() == "" and not out.exists() and not list(tmp_path.iterdir())
