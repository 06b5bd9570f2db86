"""twoterm sql (issue 11, item 6): refused escapes, read-only pragmas with arguments, streaming, time limit,
Ctrl-C, distinguishable JSON keys. Real SQLite files and real processes."""

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.store import StoreError, open_store
from twoterm_cli.store.readonly import QueryTimeout, ReadOnlyViolation, query, stream, unique_columns

from _synthetic import synthetic_record

ENDLESS = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT x FROM c"
ENDLESS_COUNT = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT COUNT(*) FROM c"


@pytest.fixture
def db(tmp_path):
    p = tmp_path / "q.db"
    store = open_store(p)
    run = store.start_run("x", [])
    arm = store.arm_id(ArmConfig(workcell="frontier_bench", policy="scripted"))
    for seed in range(3):
        store.record(run, arm, synthetic_record(seed, steps=20))
    store.finish_run(run)
    store.engine.dispose()
    return p


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.output


#: Beyond tests/test_store.py's twelve writes: escapes, unsafe functions, writing pragmas, transactions.
ESCAPES = [
    ("SELECT fts3_tokenizer('simple')", "fts3_tokenizer"),  # returns a C pointer
    ("SELECT fts3_tokenizer('mine', X'4141414141414141')", "fts3_tokenizer"),  # would install one
    ("SELECT load_extension('/nonexistent/extension')", "load_extension"),
    ("SELECT readfile('/etc/hostname')", None),
    ("SELECT writefile('written.txt', 'x')", None),
    ("SELECT edit('x')", None),
    ("PRAGMA query_only = 0", "query_only"),
    ("PRAGMA journal_mode = WAL", "journal_mode"),
    ("PRAGMA wal_checkpoint(TRUNCATE)", "wal_checkpoint"),
    ("PRAGMA optimize", "optimize"),
    ("PRAGMA foreign_keys = OFF", "foreign_keys"),
    ("PRAGMA writable_schema = ON", "writable_schema"),
    ("PRAGMA main.user_version = 7", "user_version"),
    ("BEGIN IMMEDIATE", "TRANSACTION"),
    ("SAVEPOINT s", "SAVEPOINT"),
    ("DETACH DATABASE main", "DETACH"),
    ("CREATE TEMP TABLE t(a)", "sqlite_temp_master"),
    ("CREATE TEMP VIEW v AS SELECT 1", "sqlite_temp_master"),
    ("ANALYZE", "ANALYZE"),
    ("WITH x AS (SELECT 1) DELETE FROM episodes", "DELETE"),
    ("REPLACE INTO runs(id, command, argv, started_at, status, package_version, host) VALUES (1, 'x', '[]', '2026-01-01', 'x', 'x', 'x')", "INSERT"),
    ("UPDATE steps SET t = t + 1000 RETURNING t", "UPDATE"),
    ("SELECT 1; DELETE FROM episodes", None),
]


@pytest.mark.parametrize("statement,named", ESCAPES, ids=[s for s, _ in ESCAPES])
def test_escapes_refused_and_nothing_changes(db, statement, named, monkeypatch):
    monkeypatch.chdir(db.parent)
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    files = sorted(os.listdir(db.parent))
    with pytest.raises(StoreError) as info:
        query(str(db), statement)
    if named is not None:
        # Refused by twoterm's authorizer, which names what it refused.
        assert isinstance(info.value, ReadOnlyViolation) and named in str(info.value), str(info.value)
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    assert sorted(os.listdir(db.parent)) == files
    code, out = _cli("sql", statement, "--db", db)
    assert code == 2 and out.startswith("error: ") and "Traceback" not in out
    assert query(str(db), "SELECT COUNT(*) FROM steps")[1] == [(60,)]


def test_read_only_pragmas_with_arguments_allowed(db):
    cols, rows = query(str(db), "PRAGMA table_info(episodes)")
    assert "name" in cols and "seed" in [r[cols.index("name")] for r in rows]
    # The table-valued form asks the authorizer to update sqlite_master (SQLite's doing): refused with the writes.
    with pytest.raises(ReadOnlyViolation):
        query(str(db), "SELECT name FROM pragma_table_info('episodes')")
    assert any("ix_episodes_arm_id" in r for r in query(str(db), "PRAGMA index_list(episodes)")[1])
    assert query(str(db), "PRAGMA foreign_key_list(steps)")[1]
    assert query(str(db), "PRAGMA integrity_check(1)")[1] == [("ok",)]
    assert query(str(db), "PRAGMA main.table_info(runs)")[1]
    code, out = _cli("sql", "PRAGMA table_info(episodes)", "--db", db, "--format", "csv")
    assert code == 0 and "seed,INTEGER" in out


def test_rows_stream_as_they_are_produced(db):
    t0 = time.monotonic()
    with stream(str(db), ENDLESS, timeout_s=30) as rows:
        first = []
        for r in rows:
            first.append(r[0])
            if len(first) == 5:
                break
    # An endless result still gives its first rows at once (a fetchall would hit the time limit).
    assert first == [1, 2, 3, 4, 5] and time.monotonic() - t0 < 10


def test_table_shows_a_limited_number_of_rows_and_says_so(db):
    code, out = _cli("sql", ENDLESS, "--db", db, "-f", "table")
    assert code == 0, out
    assert "│ 1000 " in out and "│ 1001 " not in out
    assert "showing the first 1000 rows" in out


def test_csv_and_tsv_stream_into_a_pipe_that_closes_early(db, tmp_path):
    for fmt, sep in (("csv", ","), ("tsv", "\t")):
        p = subprocess.Popen([sys.executable, "-m", "twoterm_cli", "sql", f"SELECT x, 'a b' AS y FROM ({ENDLESS})", "--db", str(db),
                              "--format", fmt], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        lines = [p.stdout.readline() for _ in range(3)]
        p.stdout.close()  # as `| head -3` does
        err = p.stderr.read()
        assert p.wait(timeout=60) == 0, err
        assert lines == [f"x{sep}y\n", f"1{sep}a b\n", f"2{sep}a b\n"]
        assert "Traceback" not in err and "Exception" not in err


def test_timeout_stops_a_long_query(db):
    t0 = time.monotonic()
    code, out = _cli("sql", ENDLESS_COUNT, "--db", db, "--timeout", "1")
    assert code == 2 and "stopped after 1 s" in out and "--timeout" in out, out
    assert time.monotonic() - t0 < 15
    with pytest.raises(QueryTimeout):
        query(str(db), ENDLESS_COUNT, timeout_s=0.5)
    code, out = _cli("sql", "SELECT 1", "--db", db, "--timeout", "nan")
    assert code == 2 and "--timeout" in out


def _has_open(pid: int, path: Path) -> bool:
    try:
        return any(os.readlink(f"/proc/{pid}/fd/{fd}") == str(path) for fd in os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return False


def test_ctrl_c_stops_a_running_query_at_once(db, tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "twoterm_cli", "sql", ENDLESS_COUNT, "--db", str(db)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=tmp_path, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.monotonic()
        while not _has_open(p.pid, db.resolve()):
            assert p.poll() is None and time.monotonic() - t0 < 60, p.communicate()
            time.sleep(0.05)
        time.sleep(0.5)  # inside SQLite now
        assert p.poll() is None
        sent = time.monotonic()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=20)
        assert p.returncode == 130, err
        assert time.monotonic() - sent < 5
        assert "interrupted" in err and "Traceback" not in err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_json_keeps_duplicate_column_names_distinguishable(db):
    code, out = _cli("sql", "SELECT 1 AS a, 2 AS a, 3 AS a_2, NULL AS b, 1e999 AS c", "--db", db, "--format", "json")
    assert code == 0, out
    assert json.loads(out) == [{"a": 1, "a_3": 2, "a_2": 3, "b": None, "c": None}]
    code, out = _cli("sql", "SELECT e.seed, a.id, e.id FROM episodes e JOIN arms a ON a.id = e.arm_id ORDER BY e.seed", "--db", db, "-f", "json")
    assert code == 0 and json.loads(out)[0] == {"seed": 0, "id": 1, "id_2": 1}
    code, out = _cli("sql", "SELECT 1 WHERE 0", "--db", db, "--format", "json")
    assert code == 0 and json.loads(out) == []
    assert unique_columns(["a", "a", "a", "b", "a_2"]) == ["a", "a_3", "a_4", "b", "a_2"]


def test_read_only_query_leaves_no_wal_files_and_no_change(db):
    c = sqlite3.connect(db)
    assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    c.close()
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    assert not Path(f"{db}-wal").exists()
    assert query(str(db), "SELECT COUNT(*) FROM step_clearances")[1] == [(120,)]
    assert not Path(f"{db}-wal").exists() and not Path(f"{db}-shm").exists()
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before


def test_other_databases_through_sqlalchemy_stream_and_fail_cleanly():
    # sqlite:// (in memory) takes the path every non-SQLite-file URL takes: a transaction always rolled back.
    with stream("sqlite://", ENDLESS.replace("FROM c", "FROM c LIMIT 5000", 1)) as rows:
        assert rows.columns == ["x"] and sum(1 for _ in rows) == 5000
    code, out = _cli("sql", "SELECT 1 AS a, 2 AS a", "--db", "sqlite://", "--format", "json")
    assert code == 0 and json.loads(out) == [{"a": 1, "a_2": 2}]
    for bad in ("SELEC 1", "SELECT * FROM nope"):
        code, out = _cli("sql", bad, "--db", "sqlite://")
        assert code == 2 and out.startswith("error: SQL error: ") and "Traceback" not in out
