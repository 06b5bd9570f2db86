"""`twoterm sql` output: piped CSV by default, tables that fit the terminal without cutting numbers, JSON booleans."""

import csv
import io
import json

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.cli import sql as sqlcli
from twoterm_cli.store import open_store

from _synthetic import synthetic_record


@pytest.fixture
def db(tmp_path):
    p = tmp_path / "q.db"
    store = open_store(p)
    run = store.start_run("x", [])
    arm = store.arm_id(ArmConfig(workcell="frontier_bench", policy="scripted"))
    store.record(run, arm, synthetic_record(0, steps=20, interventions=2))
    store.finish_run(run)
    store.engine.dispose()
    return p


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.output


Q = "SELECT t, rejected, slack_m, payload_x_m, -0.000123456789012 AS tiny FROM steps ORDER BY t LIMIT 3"


def test_piped_output_is_csv_with_every_digit(db):
    code, out = _cli("sql", Q, "--db", db)  # CliRunner's stdout is not a terminal
    assert code == 0, out
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == ["t", "rejected", "slack_m", "payload_x_m", "tiny"] and len(rows) == 4
    assert rows[1][1] == "1" and float(rows[1][4]) == -0.000123456789012


def test_json_booleans_are_booleans(db):
    code, out = _cli("sql", Q.replace("rejected", "s.rejected").replace("FROM steps", "FROM steps s"), "--db", db, "-f", "json")
    assert code == 0, out
    rows = json.loads(out)
    assert rows[0]["rejected"] is True and rows[2]["rejected"] is False and rows[0]["t"] == 0
    code, out = _cli("sql", "SELECT success, steps FROM episodes", "--db", db, "-f", "json")
    assert json.loads(out) == [{"success": True, "steps": 20}]


@pytest.mark.parametrize("width", [40, 80, 200])
def test_table_fits_the_terminal_and_never_cuts_a_number(db, monkeypatch, width):
    monkeypatch.setattr(sqlcli.out, "_width", width)
    code, out = _cli("sql", "SELECT * FROM steps ORDER BY t LIMIT 2", "--db", db, "-f", "table")
    assert code == 0, out
    assert "…" not in out
    assert all(len(line) <= width for line in out.splitlines()), out
    assert "-0.0001234568" in _cli("sql", Q, "--db", db, "-f", "table")[1]
    if width == 40:  # 17 columns cannot fit: one record per block
        assert "-[ row 1 ]" in out and "payload_x_m" in out
