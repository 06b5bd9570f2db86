"""`twoterm episode`: one stored episode's summary and clearance plot, and the docs' SQL for its first intervention."""

import json
import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.episode_view import load_trace, summary
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "e.db"
    store = open_store(str(path))
    run = store.start_run("synthetic", [])
    plain = store.arm_id(ArmConfig("w", "scripted"))
    filt = store.arm_id(ArmConfig("w", "scripted", "conjunctive", 0.03, None, "retreat"))
    store.record(run, plain, synthetic_record(0, steps=40, tightest=0.012))
    rec = synthetic_record(0, steps=40, tightest=0.012)
    rec.rejected[:] = False
    rec.rejected[[7, 9, 30]] = True
    rec.fallback[:] = None
    rec.fallback[[7, 9]] = "retreat"
    rec.fallback[30] = "hold"
    rec.true_clearance[7, 0] = [0.031, 0.029]
    rec.seen_clearance[7, 0] = [0.032, 0.030]
    store.record(run, filt, rec)
    return path, plain, filt


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


def test_summary_first_intervention_and_tightest(db):
    path, _, filt = db
    tr = load_trace(open_store(str(path), readonly=True), filt, 0)
    s = summary(tr, 0.020)
    assert s["steps"] == 40 and s["interventions"] == 3 and s["fallbacks"] == {"hold": 1, "retreat": 2}
    f = s["first_intervention"]
    assert f["step"] == 7 and f["fallback"] == "retreat" and f["true_mm"] == [[31.0, 29.0]]
    assert f["seen_mm"] == [[32.0, 30.0]]  # synthetic seen = true + 1 mm
    # synthetic_record puts the tightest pair (12, 11 mm) at step 20: the pair's larger one counts.
    assert s["tightest_mm"] == 12.0 and s["tightest_at"]["step"] == 20 and s["hazard"] and s["first_hazard_step"] == 20
    assert not summary(tr, 0.011)["hazard"]
    assert s["tightest_mm"] == pytest.approx(tr.pair_m.min() * 1000)


def test_episode_command_summary_plot_and_compare(db, tmp_path):
    path, plain, filt = db
    png = tmp_path / "trace.png"
    code, out = _cli("episode", "--db", path, "--arm", filt, "--seed", 0, "--plot", png, "--compare", plain)
    assert code == 0, out
    assert "step 7, fallback retreat" in out and "3 of 40 steps" in out and "hazard at 20 mm" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    code, out = _cli("episode", "--db", path, "--arm", filt, "--seed", 0, "--json")
    assert code == 0 and json.loads(out)["first_intervention"]["step"] == 7
    code, out = _cli("episode", "--db", path, "--arm", 9, "--seed", 0)
    assert code == 2 and "no arm 9" in out
    code, out = _cli("episode", "--db", path, "--arm", filt, "--seed", 5)
    assert code == 2 and "no episode at seed 5" in out and "seeds 0..0" in out


def test_schema_doc_first_intervention_query(db):
    path, _, filt = db
    text = (DOCS / "schema.md").read_text()
    block = next(b for b in re.findall(r"```sql\n(.*?)```", text, re.S) if "MIN(t) FROM steps" in b)
    rows = sqlite3.connect(path).execute(block.replace("arm_id = 2", f"arm_id = {filt}")).fetchall()
    assert [(t, fb, m, j) for t, fb, m, j, *_ in rows] == [(7, "retreat", 0, 0), (7, "retreat", 0, 1)]
    assert np.allclose([r[4] for r in rows], [31.0, 29.0]) and np.allclose([r[5] for r in rows], [32.0, 30.0])
