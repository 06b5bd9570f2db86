"""Results store: round trip, keys, crash safety, concurrency, migrations, read-only SQL."""

import hashlib
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import event, select

from twoterm_cli.arms import ArmConfig
from twoterm_cli.store import Episode, SchemaOutdated, SchemaUnknown, Step, StepClearance, StoreError, open_store
from twoterm_cli.store.engine import current_revision, head_revision, open_engine, upgrade
from twoterm_cli.store.readonly import ReadOnlyViolation, query

from _synthetic import synthetic_record

HERE = Path(__file__).parent
ARM = ArmConfig(workcell="frontier_bench", policy="scripted", predicate="conjunctive", margin_m=0.02, fallback="retreat")


def _writer(db, workcell, n, steps):
    env = dict(os.environ, PYTHONPATH=str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, str(HERE / "_writer.py"), str(db), workcell, str(n), str(steps)],
                            stdout=subprocess.PIPE, text=True, env=env)


def _check_whole(db):
    # Every stored episode has exactly its steps and per-terminal clearances.
    c = sqlite3.connect(db)
    rows = c.execute(
        "SELECT e.id, e.steps, e.n_modules, (SELECT COUNT(*) FROM steps s WHERE s.episode_id = e.id),"
        " (SELECT COUNT(*) FROM step_clearances k WHERE k.episode_id = e.id) FROM episodes e"
    ).fetchall()
    for _, steps, m, n_steps, n_clear in rows:
        assert n_steps == steps and n_clear == steps * m * 2
    c.close()
    return len(rows)


def test_round_trip(tmp_path):
    store = open_store(tmp_path / "t.db")
    run = store.start_run("frontier", ["frontier", "--margins", "20"])
    arm = store.arm_id(ARM)
    assert store.arm_id(ARM) == arm  # same config, same row
    rec = synthetic_record(7, steps=40, modules=3, tightest=0.015, interventions=4)
    assert store.record(run, arm, rec)
    with store.session() as s:
        ep = s.scalar(select(Episode))
        assert (ep.seed, ep.steps, ep.interventions, ep.n_modules) == (7, 40, 4, 3)
        assert ep.tightest_clearance_m == pytest.approx(0.015)
        steps = s.scalars(select(Step).order_by(Step.t)).all()
        assert [st.t for st in steps] == list(range(40))
        np.testing.assert_allclose([[st.payload_x_m, st.payload_y_m, st.payload_z_m] for st in steps], rec.payload_pos)
        assert [st.fallback for st in steps[:5]] == ["retreat"] * 4 + [None]
        k = s.scalars(select(StepClearance).order_by(StepClearance.t, StepClearance.module, StepClearance.terminal)).all()
        np.testing.assert_allclose(np.array([c.true_m for c in k]).reshape(40, 3, 2), rec.true_clearance)
        np.testing.assert_allclose(np.array([c.seen_m for c in k]).reshape(40, 3, 2), rec.seen_clearance)
    cols, rows = query(str(tmp_path / "t.db"), "SELECT episodes, hazard_rate, intervention_rate FROM arm_summary")
    assert rows == [(1, 1.0, pytest.approx(0.1))]
    cols, rows = query(str(tmp_path / "t.db"), "SELECT module, tightest_m FROM episode_pair_clearance ORDER BY module")
    assert rows[0] == (0, pytest.approx(0.015)) and len(rows) == 3


def test_unique_arm_seed(tmp_path):
    store = open_store(tmp_path / "t.db")
    run, arm = store.start_run("x", []), store.arm_id(ARM)
    assert store.record(run, arm, synthetic_record(1))
    assert not store.record(run, arm, synthetic_record(1))  # already stored ok: skipped
    assert store.done_seeds(arm) == {1}
    c = sqlite3.connect(tmp_path / "t.db")
    with pytest.raises(sqlite3.IntegrityError):
        c.execute("INSERT INTO episodes(arm_id, run_id, seed, status, steps, interventions, contact_steps, n_modules)"
                  " VALUES (?, ?, 1, 'ok', 0, 0, 0, 1)", (arm, run))


def test_error_episode_is_retried(tmp_path):
    store = open_store(tmp_path / "t.db")
    run, arm = store.start_run("x", []), store.arm_id(ARM)
    assert store.record(run, arm, type(synthetic_record(3)).failed(3, "physics went unstable", 1))
    assert store.done_seeds(arm) == set()
    assert store.record(run, arm, synthetic_record(3))
    assert store.done_seeds(arm) == {3} and _check_whole(tmp_path / "t.db") == 1


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_a_write_lands_after_it(tmp_path, signum):
    # Ctrl-C inside SQLAlchemy's transaction once left a connection holding
    # SQLite's write lock, so the run could not be marked interrupted (a CI
    # failure). The signal must wait for the transaction, then arrive.
    store = open_store(tmp_path / "s.db")
    run, arm = store.start_run("x", []), store.arm_id(ARM)
    sent = []

    def signal_mid_write(*_):
        if not sent:
            sent.append(signum)
            os.kill(os.getpid(), signum)

    def on_term(*_):
        raise KeyboardInterrupt

    # Python's own Ctrl-C handler, as in a terminal (a background job starts with SIGINT ignored).
    previous = signal.signal(signal.SIGTERM, on_term), signal.signal(signal.SIGINT, signal.default_int_handler)
    event.listen(store.engine, "before_cursor_execute", signal_mid_write)
    try:
        with pytest.raises(KeyboardInterrupt):
            store.record(run, arm, synthetic_record(1))
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back as it was
        assert signal.getsignal(signal.SIGTERM) is on_term
    finally:
        event.remove(store.engine, "before_cursor_execute", signal_mid_write)
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
    assert sent == [signum]
    assert store.engine.pool.checkedout() == 0
    assert store.done_seeds(arm) == {1} and _check_whole(tmp_path / "s.db") == 1  # the episode went in whole
    store.finish_run(run, "interrupted")  # no lock left behind
    assert sqlite3.connect(tmp_path / "s.db").execute("SELECT status FROM runs").fetchall() == [("interrupted",)]


def test_sigkill_mid_episode_leaves_no_partial_episode_and_resume_completes(tmp_path):
    db = tmp_path / "k.db"
    open_store(db)
    p = _writer(db, "kill", 6, 4000)
    for line in p.stdout:
        if line.strip() == "begin 2":
            break
    os.kill(p.pid, signal.SIGKILL)  # inside store.record of seed 2
    p.wait()
    stored = _check_whole(db)
    assert stored == 2  # seeds 0 and 1; seed 2 was rolled back entirely
    p = _writer(db, "kill", 6, 4000)
    out = p.communicate()[0]
    assert p.returncode == 0 and "begin 0" not in out and "begin 2" in out
    assert _check_whole(db) == 6
    c = sqlite3.connect(db)
    assert sorted(r[0] for r in c.execute("SELECT seed FROM episodes")) == list(range(6))


def test_two_processes_record_into_one_file(tmp_path):
    db = tmp_path / "c.db"
    open_store(db)
    a, b = _writer(db, "arm_a", 8, 500), _writer(db, "arm_b", 8, 500)
    assert a.wait(timeout=120) == 0 and b.wait(timeout=120) == 0
    assert _check_whole(db) == 16


@pytest.mark.parametrize("revision", ["0001", "0002", "0003", "0004"])
def test_fixture_of_earlier_revision_upgrades_then_works(tmp_path, revision):
    db = tmp_path / "old.db"
    shutil.copy(HERE / "fixtures" / f"twoterm_rev{revision}.db", db)
    with pytest.raises(SchemaOutdated, match="twoterm db upgrade"):
        open_store(db)
    engine = open_engine(db, check=False)
    assert current_revision(engine) == revision
    upgrade(engine)
    assert current_revision(engine) == head_revision()
    store = open_store(db)
    # The fixture's own episode survived and the views see it.
    _, rows = query(str(db), "SELECT workcell, episodes FROM arm_summary ORDER BY arm_id")
    assert rows[0] == ("fixture_bench", 1)
    _, rows = query(str(db), "SELECT fallback_held, no_direction FROM steps WHERE episode_id = 1")
    # Before 0003 the per-step fallback detail did not exist; the 0003 fixture held none.
    assert set(rows) == ({(None, None)} if revision < "0003" else {(0, 0)})
    _, rows = query(str(db), "SELECT inherited_steps, forecast_err_median_m FROM episodes WHERE id = 1")
    assert rows == [(0, None)]
    run, arm = store.start_run("x", []), store.arm_id(ARM)
    # The fixture's run predates provenance (0005): unknown, not guessed; a new run records this machine's.
    prov = store.run_provenance()
    assert not prov[1].recorded and prov[1].cpu_model == "unknown" and prov[1].twoterm == "0.1.0"
    assert prov[run].recorded and prov[run].numpy == np.__version__
    rec = synthetic_record(5)
    rec.activations = {("two_site", 0.02): 7}
    assert store.record(run, arm, rec)
    assert _check_whole(db) == 2
    assert ("two_site", 0.02, 7) in query(str(db), "SELECT predicate, margin_m, active_steps FROM predicate_activations")[1]


def test_unknown_revision_refused(tmp_path):
    db = tmp_path / "new.db"
    open_store(db)
    c = sqlite3.connect(db)
    c.execute("UPDATE alembic_version SET version_num = '9999'")
    c.commit()
    c.close()
    with pytest.raises(SchemaUnknown, match="9999"):
        open_store(db)


def test_missing_or_readonly_directory(tmp_path, monkeypatch):
    with pytest.raises(StoreError, match="does not exist"):
        open_store(tmp_path / "missing" / "t.db")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            # Root can write anywhere (as in CI); make the permission check answer as it would for a user.
            import twoterm_cli.store.engine as engine

            real = engine.os.access
            monkeypatch.setattr(engine.os, "access", lambda p, mode: False if (mode & os.W_OK and str(p).startswith(str(ro))) else real(p, mode))
        with pytest.raises(StoreError, match="not writable"):
            open_store(ro / "t.db")
        assert not (ro / "t.db").exists()
    finally:
        ro.chmod(0o700)


WRITES = [
    "INSERT INTO runs(command, argv, started_at, status, package_version, host) VALUES ('x','[]','2026-01-01','x','x','x')",
    "UPDATE arms SET workcell = 'x'",
    "DELETE FROM episodes",
    "DROP TABLE steps",
    "DROP VIEW arm_summary",
    "CREATE TABLE z(a)",
    "ALTER TABLE runs ADD COLUMN z",
    "ATTACH DATABASE 'other.db' AS other",
    "PRAGMA user_version = 5",
    "PRAGMA journal_mode = DELETE",
    "VACUUM",
    "REINDEX",
]


@pytest.mark.parametrize("statement", WRITES)
def test_sql_refuses_writes_and_changes_nothing(tmp_path, statement, monkeypatch):
    monkeypatch.chdir(tmp_path)
    db = tmp_path / "r.db"
    store = open_store(db)
    store.record(store.start_run("x", []), store.arm_id(ARM), synthetic_record(1))
    store.engine.dispose()
    sqlite3.connect(db).execute("PRAGMA wal_checkpoint(TRUNCATE)").close()
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    with pytest.raises(ReadOnlyViolation, match="read-only"):
        query(str(db), statement)
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    assert not (tmp_path / "other.db").exists()
    assert query(str(db), "SELECT COUNT(*) FROM steps")[1] == [(50,)]


def test_database_url_forms(tmp_path, monkeypatch):
    from twoterm_cli.store import database_url

    monkeypatch.delenv("TWOTERM_DB", raising=False)
    assert database_url(None) == "sqlite:///twoterm.db"
    monkeypatch.setenv("TWOTERM_DB", str(tmp_path / "e.db"))
    assert database_url(None) == f"sqlite:///{tmp_path / 'e.db'}"
    assert database_url("postgresql+psycopg://u@h/db") == "postgresql+psycopg://u@h/db"


def test_db_and_sql_commands(tmp_path):
    from typer.testing import CliRunner

    from twoterm_cli.cli import app

    db = tmp_path / "old.db"
    shutil.copy(HERE / "fixtures" / "twoterm_rev0001.db", db)
    r = CliRunner().invoke(app, ["sql", "SELECT 1", "--db", str(db)])
    assert r.exit_code == 0  # reading needs no upgrade
    r = CliRunner().invoke(app, ["db", "info", "--db", str(db)])
    assert r.exit_code == 0 and "0001" in r.output and "needs `twoterm db upgrade`" in r.output
    r = CliRunner().invoke(app, ["db", "upgrade", "--db", str(db)])
    assert r.exit_code == 0 and f"0001 -> {head_revision()}" in r.output
    r = CliRunner().invoke(app, ["db", "info", "--db", str(db)])
    assert "current" in r.output and "episodes" in r.output
    r = CliRunner().invoke(app, ["sql", "SELECT seed, status FROM episodes", "--db", str(db), "--format", "csv"])
    assert r.exit_code == 0 and r.output.splitlines()[:2] == ["seed,status", "0,ok"]
    r = CliRunner().invoke(app, ["sql", "SELECT seed FROM episodes", "--db", str(db), "--format", "json"])
    assert r.exit_code == 0 and '"seed": 0' in r.output
    r = CliRunner().invoke(app, ["sql", "DELETE FROM episodes", "--db", str(db)])
    assert r.exit_code == 2 and "read-only" in r.output
    r = CliRunner().invoke(app, ["db", "info", "--db", str(tmp_path / "nope.db")])
    assert r.exit_code == 2 and "no database" in r.output
