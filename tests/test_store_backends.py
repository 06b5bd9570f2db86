"""The store on SQLite and on a real PostgreSQL server (tests/_postgres.py), the same tests on both.

Migrations from every earlier revision, round trip, conflict-skip on (arm,
seed), resume after a killed writer, concurrent writers and creators,
read-only SQL refusals and the report: what works on a SQLite file must work
the same on a PostgreSQL URL. tests/test_store.py and tests/test_sql.py hold
the SQLite-only cases (files, pragmas, the authorizer).
"""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest
from sqlalchemy import Boolean, DateTime, MetaData, create_engine, func, select, text
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.store import SchemaOutdated, StoreError, open_store
from twoterm_cli.store.engine import current_revision, database_url, head_revision, open_engine, upgrade
from twoterm_cli.store.readonly import QueryTimeout, ReadOnlyViolation, query

from _procs import child_env as _env, race as _race
from _synthetic import synthetic_record

HERE = Path(__file__).parent
ARM = ArmConfig(workcell="frontier_bench", policy="scripted", predicate="conjunctive", margin_m=0.02, fallback="retreat")




def _scalar(db, sql):
    engine = create_engine(database_url(db))
    try:
        with engine.connect() as c:
            return c.execute(text(sql)).scalar()
    finally:
        engine.dispose()


def _check_whole(db) -> int:
    """Every stored episode has exactly its steps and per-terminal clearances; return how many are stored."""
    engine = create_engine(database_url(db))
    try:
        with engine.connect() as c:
            rows = c.execute(text(
                "SELECT e.steps, e.n_modules, (SELECT COUNT(*) FROM steps s WHERE s.episode_id = e.id),"
                " (SELECT COUNT(*) FROM step_clearances k WHERE k.episode_id = e.id) FROM episodes e")).all()
    finally:
        engine.dispose()
    for steps, m, n_steps, n_clear in rows:
        assert n_steps == steps and n_clear == steps * m * 2
    return len(rows)


def _load_fixture(url: str, revision: str) -> None:
    """Put the SQLite fixture of ``revision`` into the empty database ``url``: schema at that revision, then its rows."""
    engine = open_engine(url, check=False)
    upgrade(engine, revision)
    src = sqlite3.connect(HERE / "fixtures" / f"twoterm_rev{revision}.db")
    meta = MetaData()
    meta.reflect(engine)
    with engine.begin() as conn:
        for table in meta.sorted_tables:  # parents first
            if table.name == "alembic_version":
                continue
            cur = src.execute(f'SELECT * FROM "{table.name}"')
            names = [d[0] for d in cur.description]
            rows = []
            for r in cur:
                row = {}
                for n, v in zip(names, r):
                    t = table.c[n].type
                    if v is not None and isinstance(t, Boolean):
                        v = bool(v)
                    elif isinstance(v, str) and isinstance(t, DateTime):
                        v = datetime.fromisoformat(v)
                    row[n] = v
                rows.append(row)
            if rows:
                conn.execute(table.insert(), rows)
            if "id" in table.c and engine.dialect.name == "postgresql":
                # Explicit ids do not move a serial column's sequence.
                conn.execute(text(f"SELECT setval(pg_get_serial_sequence('{table.name}', 'id'), (SELECT MAX(id) FROM {table.name}))"))
    src.close()
    engine.dispose()


@pytest.mark.parametrize("revision", ["0001", "0002", "0003", "0004"])
def test_every_earlier_revision_upgrades_then_works(db_url, revision):
    if db_url.startswith("postgresql"):
        _load_fixture(db_url, revision)
    else:
        import shutil

        shutil.copy(HERE / "fixtures" / f"twoterm_rev{revision}.db", db_url)
    with pytest.raises(SchemaOutdated, match="twoterm db upgrade"):
        open_store(db_url)
    engine = open_engine(db_url, check=False)
    assert current_revision(engine) == revision
    engine.dispose()
    r = CliRunner().invoke(app, ["db", "upgrade", "--db", db_url])
    assert r.exit_code == 0 and f"{revision} -> {head_revision()}" in r.output, r.output
    store = open_store(db_url)
    _, rows = query(db_url, "SELECT workcell, episodes FROM arm_summary ORDER BY arm_id")
    assert rows[0] == ("fixture_bench", 1)
    _, rows = query(db_url, "SELECT fallback_held, no_direction FROM steps WHERE episode_id = 1")
    assert {tuple(None if v is None else bool(v) for v in r) for r in rows} == ({(None, None)} if revision < "0003" else {(False, False)})
    _, rows = query(db_url, "SELECT inherited_steps, forecast_err_median_m FROM episodes WHERE id = 1")
    assert rows == [(0, None)]
    run, arm = store.start_run("x", []), store.arm_id(ARM)
    rec = synthetic_record(5)
    rec.activations = {("two_site", 0.02): 7}
    assert store.record(run, arm, rec)
    assert _check_whole(db_url) == 2
    assert ("two_site", 0.02, 7) in query(db_url, "SELECT predicate, margin_m, active_steps FROM predicate_activations")[1]
    store.engine.dispose()


def test_postgres_schema_names_its_constraints(pg_url):
    # The naming convention names every key on servers other than SQLite, so a later migration can address them.
    open_store(pg_url).engine.dispose()
    _, rows = query(pg_url, "SELECT conname FROM pg_constraint c JOIN pg_class t ON t.oid = c.conrelid"
                            " WHERE t.relname IN ('arms', 'episodes') ORDER BY conname")
    names = {r[0] for r in rows}
    assert {"pk_arms", "pk_episodes", "uq_arms_config_hash", "uq_episodes_arm_seed", "fk_episodes_arm_id_arms"} <= names
    _, rows = query(pg_url, "SELECT success_rate, hazard_rate FROM arm_summary")
    assert rows == []


def test_sqlite_schema_is_the_one_it_always_was(tmp_path):
    # Portable migrations must not change a SQLite file: unnamed keys (as in
    # tests/fixtures and every existing database), the views' original text.
    db = tmp_path / "s.db"
    open_store(db).engine.dispose()
    c = sqlite3.connect(db)
    ddl = {name: sql for name, sql in c.execute("SELECT name, sql FROM sqlite_master WHERE sql IS NOT NULL")}
    c.close()
    assert not any("CONSTRAINT pk_" in v or "CONSTRAINT fk_" in v or "CONSTRAINT uq_arms" in v for v in ddl.values())
    assert "UNIQUE (config_hash)" in ddl["arms"] and "CONSTRAINT uq_episodes_arm_seed UNIQUE (arm_id, seed)" in ddl["episodes"]
    assert ddl["arm_summary"].startswith("CREATE VIEW arm_summary AS\nSELECT a.id AS arm_id")
    assert "AVG(CASE WHEN e.success THEN 1.0 ELSE 0.0 END) AS success_rate" in ddl["arm_summary"]


def test_round_trip_and_conflict_skip(db_url):
    store = open_store(db_url)
    run = store.start_run("frontier", ["frontier"])
    arm = store.arm_id(ARM)
    assert store.arm_id(ARM) == arm
    rec = synthetic_record(7, steps=40, modules=3, tightest=0.015, interventions=4)
    assert store.record(run, arm, rec)
    assert not store.record(run, arm, synthetic_record(7))  # (arm, seed) stored: skipped
    assert store.done_seeds(arm) == {7}
    assert store.record(run, arm, type(rec).failed(8, "physics went unstable", 1))
    assert store.done_seeds(arm) == {7}
    assert store.record(run, arm, synthetic_record(8))  # an error row is replaced
    assert store.done_seeds(arm) == {7, 8} and _check_whole(db_url) == 2
    cols, rows = query(db_url, "SELECT episodes, hazard_rate, intervention_rate FROM arm_summary")
    assert rows == [(2, 0.5, pytest.approx(4 / 90))] and all(type(v) in (int, float) for v in rows[0])
    _, rows = query(db_url, "SELECT module, tightest_m FROM episode_pair_clearance WHERE seed = 7 ORDER BY module")
    assert rows[0] == (0, pytest.approx(0.015)) and len(rows) == 3
    store.engine.dispose()




# The concurrency and crash tests run on PostgreSQL here; their SQLite twins are
# tests/test_store.py (killed writer, two files' writers) and tests/test_reliability.py (races).

def test_two_writers_on_the_same_arm_neither_duplicate_nor_lose(tmp_path, pg_url):
    db_url = pg_url
    open_store(db_url).engine.dispose()
    n = 16
    stored = {}
    for lines in _race(tmp_path, 2, "record", db_url, n, 100):
        for line in lines:
            if line.strip():
                seed, ok = map(int, line.split())
                stored.setdefault(seed, []).append(ok)
    # Each (arm, seed) stored exactly once, by whichever writer came first; the other skipped it.
    assert sorted(stored) == list(range(n)) and all(sorted(v) == [0, 1] for v in stored.values())
    assert _check_whole(db_url) == n
    assert _scalar(db_url, "SELECT COUNT(*) FROM arms") == 1
    assert _scalar(db_url, "SELECT COUNT(*) FROM runs WHERE status = 'finished'") == 2


def test_processes_creating_one_new_database_at_once_all_succeed(tmp_path, pg_url):
    db_url = pg_url
    outs = _race(tmp_path, 3, "create", db_url)
    assert all(lines[0] == "ok" for lines in outs), outs
    assert _scalar(db_url, "SELECT version_num FROM alembic_version") == head_revision()
    assert _scalar(db_url, "SELECT COUNT(*) FROM alembic_version") == 1


def test_killed_writer_leaves_no_partial_episode_and_resume_completes(pg_url):
    db_url = pg_url
    open_store(db_url).engine.dispose()

    def writer():
        return subprocess.Popen([sys.executable, str(HERE / "_writer.py"), db_url, "kill", "5", "1500"],
                                stdout=subprocess.PIPE, text=True, env=_env())

    p = writer()
    for line in p.stdout:
        if line.strip() == "begin 2":
            break
    os.kill(p.pid, signal.SIGKILL)  # inside store.record of seed 2
    p.wait()
    assert _check_whole(db_url) == 2  # seeds 0 and 1; seed 2 rolled back entirely
    p = writer()
    out = p.communicate(timeout=120)[0]
    assert p.returncode == 0 and "begin 0" not in out and "begin 2" in out
    assert _check_whole(db_url) == 5
    _, rows = query(db_url, "SELECT seed FROM episodes ORDER BY seed")
    assert rows == [(s,) for s in range(5)]


#: Statements that write or escape, refused on both servers with nothing changed.
WRITES = [
    "INSERT INTO runs(command, argv, started_at, status, package_version, host) VALUES ('x','[]','2026-01-01','x','x','x')",
    "UPDATE arms SET workcell = 'x'",
    "DELETE FROM episodes",
    "DROP TABLE steps",
    "DROP VIEW arm_summary",
    "CREATE TABLE z(a int)",
    "ALTER TABLE runs ADD COLUMN z int",
    "WITH x AS (SELECT 1) DELETE FROM episodes",
    "UPDATE steps SET t = t + 1000 RETURNING t",
    "SELECT 1; DELETE FROM episodes",
    "BEGIN",
]
#: Escapes only a PostgreSQL server would take.
PG_WRITES = [
    "  /* a comment */ (DELETE FROM episodes)",
    "COMMIT; DELETE FROM episodes",
    "SELECT 1; COMMIT; DELETE FROM episodes",
    "WITH x AS (DELETE FROM episodes RETURNING 1) SELECT * FROM x",
    "SELECT nextval('runs_id_seq')",
    "SELECT set_config('statement_timeout', '0', false)",
    "SELECT * FROM episodes FOR UPDATE",
    "SELECT lo_create(0)",
    "SELECT pg_terminate_backend(pg_backend_pid())",
    "SET TRANSACTION READ WRITE",
    "TRUNCATE episodes CASCADE",
    "COPY episodes TO STDOUT",
]


def _fingerprint(db):
    counts = " UNION ALL ".join(f"SELECT '{t}', COUNT(*) FROM {t}" for t in ("runs", "arms", "episodes", "steps", "step_clearances"))
    return query(db, counts)[1] + query(db, "SELECT id, workcell FROM arms UNION ALL SELECT MAX(id), 'max run' FROM runs")[1]


@pytest.fixture
def filled(db_url):
    store = open_store(db_url)
    run = store.start_run("x", [])
    arm = store.arm_id(ARM)
    for seed in range(2):
        store.record(run, arm, synthetic_record(seed, steps=20))
    store.finish_run(run)
    store.engine.dispose()
    return db_url


def test_sql_refuses_writes_and_changes_nothing(filled):
    pg = filled.startswith("postgresql")
    before = _fingerprint(filled)
    for statement in WRITES + (PG_WRITES if pg else []):
        # SQLite's module refuses a second statement before the authorizer sees it (a plain SQL error).
        expected = StoreError if (not pg and ";" in statement) else ReadOnlyViolation
        with pytest.raises(expected, match="read-only|one statement") as info:
            query(filled, statement)
        assert "\n" not in str(info.value), statement
        assert _fingerprint(filled) == before, statement
    # Nothing was left open: the next statement runs normally.
    assert query(filled, "SELECT COUNT(*) FROM arm_summary")[1] == [(1,)]


ENDLESS_COUNT = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT COUNT(*) FROM c"


def test_sql_time_limit_and_streaming(filled):
    t0 = time.monotonic()
    with pytest.raises(QueryTimeout, match="--timeout"):
        query(filled, ENDLESS_COUNT, timeout_s=0.5)
    assert time.monotonic() - t0 < 10
    cols, rows = query(filled, "SELECT seed, COUNT(*) AS n, 100 % 7 AS m FROM episode_pair_clearance GROUP BY seed ORDER BY seed")
    assert cols == ["seed", "n", "m"] and rows == [(0, 1, 2), (1, 1, 2)]


def test_cli_db_sql_and_report_agree_across_backends(tmp_path, postgres_server):
    # The same episodes in a SQLite file and a PostgreSQL database give byte-identical reports.
    dbs = {"sqlite": str(tmp_path / "r.db"), "postgresql": postgres_server.new_database()}
    for db in dbs.values():
        store = open_store(db)
        run = store.start_run("frontier", ["frontier"])
        arms = [ArmConfig(workcell="frontier_bench", policy="scripted"), ARM]
        for i, arm in enumerate(arms):
            a = store.arm_id(arm)
            for seed in range(6):
                store.record(run, a, synthetic_record(seed, tightest=0.01 if (seed + i) % 3 == 0 else None, success=seed % 2 == 0,
                                                      interventions=3 * i))
        store.finish_run(run)
        store.engine.dispose()
    runner = CliRunner()
    outputs = {}
    for name, db in dbs.items():
        r = runner.invoke(app, ["db", "info", "--db", db])
        assert r.exit_code == 0 and "current" in r.output and head_revision() in r.output, r.output
        r = runner.invoke(app, ["sql", "SELECT predicate, episodes, hazard_rate FROM arm_summary ORDER BY arm_id", "--db", db, "-f", "csv"])
        assert r.exit_code == 0, r.output
        outputs[name] = r.output
        r = runner.invoke(app, ["sql", "DELETE FROM episodes", "--db", db])
        assert r.exit_code == 2 and "read-only" in r.output
        out = tmp_path / f"report-{name}"
        r = runner.invoke(app, ["report", "--db", db, "--out", str(out)])
        assert r.exit_code == 0, r.output
    assert outputs["sqlite"] == outputs["postgresql"] and "none,6,0.333" in outputs["sqlite"]
    a, b = tmp_path / "report-sqlite", tmp_path / "report-postgresql"
    texts = sorted(p.name for p in a.iterdir() if p.suffix in (".md", ".csv", ".tex"))
    assert texts and texts == sorted(p.name for p in b.iterdir() if p.suffix in (".md", ".csv", ".tex"))
    for name in texts:
        assert (a / name).read_text() == (b / name).read_text(), name


def test_unreachable_server_is_one_clean_line():
    r = CliRunner().invoke(app, ["db", "info", "--db", "postgresql+psycopg://nobody@127.0.0.1:1/none"])
    assert r.exit_code == 2 and "Traceback" not in r.output and "127.0.0.1" in r.output
    for command in (["sql", "SELECT 1"], ["report"], ["frontier", "--episodes", "1", "--quiet"]):
        r = CliRunner().invoke(app, [*command, "--db", "postgresql+psycopg://nobody:secret@127.0.0.1:1/none"])
        assert r.exit_code == 2 and "Traceback" not in r.output and "secret" not in r.output, r.output
        assert r.output.startswith("error: ") and "127.0.0.1" in r.output and len(r.output.strip().splitlines()) == 1
