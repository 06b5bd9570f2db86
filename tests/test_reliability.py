"""Reliability (issue 11, items 2-5): concurrent writers and dead parents, bounds, clean one-line errors,
literal printing of user input and data, and databases that are refused staying byte-for-byte unchanged.

Real processes, real signals and real SQLite files throughout; the tests that
need a private mount (a full disk, a read-only filesystem) skip where
``unshare --mount`` is not allowed.
"""

import hashlib
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.running.experiments import ExperimentError, Settings, frontier
from twoterm_cli.store import open_store
from twoterm_cli.store.engine import head_revision

from _procs import child_env as _env, race as _race
from _synthetic import synthetic_record

HERE = Path(__file__).parent


# -- helpers ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def short_workcell(tmp_path_factory):
    from twoterm_cli._resources import workcells_dir

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    p = tmp_path_factory.mktemp("wc") / "short_bench.toml"
    p.write_text(text.replace('name = "frontier_bench"', 'name = "short_bench"').replace("max_steps = 300", "max_steps = 40"))
    return str(p)


def _cli(*args):
    """Return (exit code, output, exception) of the command run in this process."""
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.output, r.exception


def _assert_clean_error(code, output, exc, *needles):
    # Exit 2, one line that starts with "error:", no traceback (a crash gives exit 1 and an exception).
    assert code == 2, output
    assert isinstance(exc, SystemExit), repr(exc)
    assert "Traceback" not in output
    lines = [x for x in output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), output
    for n in needles:
        assert n in output, output


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _side_files(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(path.name) and p.name != path.name)




def _synthetic_db(path: Path, workcell: str = "frontier_bench", episodes: int = 4, steps: int = 50) -> Path:
    store = open_store(path)
    run = store.start_run("x", [])
    for arm in (ArmConfig(workcell=workcell, policy="scripted"),
                ArmConfig(workcell=workcell, policy="scripted", predicate="conjunctive", margin_m=0.02, fallback="retreat")):
        a = store.arm_id(arm)
        for seed in range(episodes):
            store.record(run, a, synthetic_record(seed, steps=steps, modules=1, tightest=0.01 * (seed + 1)))
    store.finish_run(run)
    store.engine.dispose()
    return path


def _interactive():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "twoterm_cli", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=_env(), cwd=cwd, preexec_fn=_interactive)


def _episodes(db) -> int:
    try:
        c = sqlite3.connect(db)
        try:
            return c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
        finally:
            c.close()
    except sqlite3.OperationalError:
        return 0


def _wait_for(cond, timeout=120, every=0.2):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if cond():
            return True
        time.sleep(every)
    return False


def _children(pid):
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(x) for x in (task / "children").read_text().split()]
    return out


def _gone(pid) -> bool:
    # An orphan's zombie may linger if PID 1 does not reap: it runs nothing.
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def _check_whole(db) -> int:
    c = sqlite3.connect(db)
    assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = c.execute(
        "SELECT e.steps, e.n_modules, (SELECT COUNT(*) FROM steps s WHERE s.episode_id = e.id),"
        " (SELECT COUNT(*) FROM step_clearances k WHERE k.episode_id = e.id) FROM episodes e"
    ).fetchall()
    c.close()
    for steps, m, n_steps, n_clear in rows:
        assert n_steps == steps and n_clear == steps * m * 2
    return len(rows)




# -- 2. concurrency and dead parents ----------------------------------------------

def test_two_writers_storing_the_same_episodes_skip_instead_of_failing(tmp_path):
    db = tmp_path / "race.db"
    open_store(db).engine.dispose()
    n = 24
    outs = _race(tmp_path, 2, "record", db, n, 300)
    stored = {}
    for lines in outs:
        for line in lines:
            if line.strip():
                seed, ok = map(int, line.split())
                stored.setdefault(seed, []).append(ok)
    # Each (arm, seed) is stored exactly once, by whichever writer came first; the other skipped it.
    assert sorted(stored) == list(range(n)) and all(sorted(v) == [0, 1] for v in stored.values())
    assert _check_whole(db) == n
    c = sqlite3.connect(db)
    assert c.execute("SELECT COUNT(*) FROM arms").fetchone()[0] == 1  # the arm too was inserted once
    assert c.execute("SELECT status FROM runs").fetchall() == [("finished",), ("finished",)]


def test_processes_creating_the_same_new_database_at_once_all_succeed(tmp_path):
    for attempt in range(3):
        db = tmp_path / f"new{attempt}.db"
        outs = _race(tmp_path, 3, "create", db)
        assert all(lines[0] == "ok" for lines in outs), outs
        c = sqlite3.connect(db)
        assert c.execute("SELECT version_num FROM alembic_version").fetchall() == [(head_revision(),)]
        assert {"runs", "arms", "episodes", "steps"} <= {r[0] for r in c.execute("SELECT name FROM sqlite_master")}
        c.close()


def test_two_commands_sharing_an_arm_at_once(tmp_path, short_workcell):
    # Both include the unfiltered arm; whichever stores a seed second skips it.
    db = tmp_path / "shared.db"
    assert _cli("db", "upgrade", "--db", db)[0] == 0
    common = ["frontier", "--predicate", "conj", "--episodes", 3, "--workers", 1, "--workcell", short_workcell, "--quiet", "--db", db]
    a, b = _spawn([*common, "--margins", "10"], tmp_path), _spawn([*common, "--margins", "20"], tmp_path)
    added = skipped = 0
    for p in (a, b):
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        assert "Traceback" not in err
        added += int(re.search(r"(\d+) episodes added", out).group(1))
        m = re.search(r"(\d+) skipped, already stored by another command", out)
        skipped += int(m.group(1)) if m else 0
    assert added == 9 and _check_whole(db) == 9
    assert added + skipped <= 12


def _hold_a_run(db):
    """Start a process that opens a run and then waits; return it once the run row exists."""
    code = ("import sys, time; from twoterm_cli.store import open_store; s = open_store(sys.argv[1]);"
            " print(s.start_run('holder', []), flush=True); time.sleep(600)")
    p = subprocess.Popen([sys.executable, "-c", code, str(db)], stdout=subprocess.PIPE, text=True, env=_env())
    run_id = int(p.stdout.readline())
    return p, run_id


def _status(db, run_id):
    c = sqlite3.connect(db)
    try:
        return c.execute("SELECT status FROM runs WHERE id = ?", (run_id,)).fetchone()[0]
    finally:
        c.close()


def test_runs_whose_process_died_are_marked_interrupted_when_the_next_command_opens(tmp_path):
    db = tmp_path / "stale.db"
    open_store(db).engine.dispose()
    p, run_id = _hold_a_run(db)
    try:
        open_store(db).engine.dispose()
        assert _status(db, run_id) == "running"  # its process is alive
    finally:
        p.kill()
        p.wait()
    c = sqlite3.connect(db)
    # A run on another machine: its pid means nothing here, so it is left alone.
    c.execute("INSERT INTO runs(command, argv, started_at, status, package_version, host, pid)"
              " VALUES ('x', '[]', '2026-01-01 00:00:00', 'running', 'x', 'elsewhere.example', ?)", (p.pid,))
    # A reused pid: this very process is alive, but it started after this run did.
    c.execute("INSERT INTO runs(command, argv, started_at, status, package_version, host, pid)"
              " VALUES ('x', '[]', '2000-01-01 00:00:00', 'running', 'x', ?, ?)", (socket.gethostname(), os.getpid()))
    c.commit()
    c.close()
    # Reading does not write.
    assert _cli("report", "--db", db)[0] == 2  # no finished episodes: an error, but no change either
    assert _status(db, run_id) == "running"
    open_store(db).engine.dispose()
    c = sqlite3.connect(db)
    assert c.execute("SELECT status FROM runs ORDER BY id").fetchall() == [("interrupted",), ("running",), ("interrupted",)]
    c.close()


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_workers_exit_with_their_parent_and_sigterm_saves_like_ctrl_c(tmp_path, short_workcell, sig):
    args = ["frontier", "--predicate", "conj", "--margins", "20", "--episodes", 12, "--workers", 2, "--workcell", short_workcell, "--quiet"]
    db = tmp_path / "cut.db"
    p = _spawn([*args, "--db", db], tmp_path)
    workers = []
    try:
        assert _wait_for(lambda: p.poll() is not None or _episodes(db) >= 2), p.communicate()
        assert p.poll() is None, p.communicate()
        workers = _children(p.pid)
        assert len(workers) == 2
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=120)
        if sig == "SIGTERM":
            assert p.returncode == 143, err
            assert "run the same command again" in err and "Traceback" not in err
        else:
            assert p.returncode == -signal.SIGKILL
        # Workers do not outlive the parent, whether it saved (SIGTERM) or was killed (SIGKILL).
        assert _wait_for(lambda: all(_gone(w) for w in workers), timeout=15, every=0.1), [w for w in workers if not _gone(w)]
    finally:
        for w in workers:
            if not _gone(w):
                os.kill(w, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
            p.wait()
    partial = _check_whole(db)
    assert 2 <= partial < 24
    assert _status(db, 1) == ("interrupted" if sig == "SIGTERM" else "running")
    # The next command marks the killed run interrupted and completes the rest.
    code, out, _ = _cli(*args, "--db", db)
    assert code == 0, out
    assert f"{24 - partial} episodes added" in out
    c = sqlite3.connect(db)
    assert c.execute("SELECT status FROM runs ORDER BY id").fetchall() == [("interrupted",), ("finished",)]
    c.close()


# -- 3. bounds and bad values -------------------------------------------------------

BOUNDS = [
    (["frontier", "--episodes", "1000000000"], "--episodes"),
    (["frontier", "--episodes", "100001"], "--episodes"),
    (["frontier", "--workers", "1000"], "--workers"),
    (["frontier", "--horizon", "100000000"], "--horizon"),
    (["frontier", "--horizon", "51"], "--horizon"),
    (["frontier", "--max-steps", "100000000"], "--max-steps"),
    (["frontier", "--seed-start", str(2**63 - 1), "--episodes", "2"], "signed 64-bit"),
    (["frontier", "--seed-start", str(2**64)], "signed 64-bit"),
    (["reach", "--seed-start", str(2**63 - 191)], "signed 64-bit"),
    (["frontier", "--allowance", "nan"], "--allowance"),
    (["frontier", "--allowance", "1e400"], "--allowance"),
    (["frontier", "--margins", "nan"], "finite"),
    (["frontier", "--margins", "10,inf"], "finite"),
    (["frontier", "--floors", "nan", "--predicate", "composite"], "finite"),
    (["frontier", "--predicate", "contact", "--margins", "10"], "takes no margin"),
    (["frontier", "--predicate", "contact", "--margins", "nan"], "--margins"),
    (["fallback", "--predicate", "contact", "--margin", "5"], "takes no margin"),
    (["fallback", "--margin", "nan"], "--margin"),
    (["noise", "--predicate", "contact", "--margin", "5"], "takes no margin"),
    (["noise", "--margin", "inf"], "--margin"),
    (["noise", "--terminal-sigma", "nan"], "finite"),
]


@pytest.mark.parametrize("args,message", BOUNDS, ids=[" ".join(a) for a, _ in BOUNDS])
def test_bounds_checked_before_anything_is_written(tmp_path, args, message):
    db = tmp_path / "bad.db"
    _assert_clean_error(*_cli(*args, "--db", db, "--quiet"), message)
    assert not db.exists()


def test_contact_monitor_takes_no_margin():
    s = Settings(workcells=("frontier_bench",), episodes=2, workers=1)
    plan = frontier(s, "contact", [])
    assert [(a.predicate, a.margin_m) for a in plan.arms] == [("none", None), ("contact", None)]
    with pytest.raises(ExperimentError, match="takes no margin"):
        frontier(s, "contact", [0.01])
    with pytest.raises(ExperimentError, match="takes no margin"):
        frontier(s, "contact", [float("nan")])


@pytest.mark.parametrize("allowance", ["nan", "inf", "1e400", "-1"])
def test_report_allowance_validated(tmp_path, allowance):
    db = _synthetic_db(tmp_path / "r.db")
    before = _digest(db)
    _assert_clean_error(*_cli("report", "--db", db, "--allowance", allowance), "--allowance")
    assert _digest(db) == before


# -- 4. one clean line, never a traceback -----------------------------------------------

def _bad_db(kind: str, tmp_path: Path) -> tuple[str, Path | None, str]:
    """Return (--db value, the file to keep unchanged or None, a word the message must hold)."""
    p = tmp_path / f"{kind}.db"
    if kind == "directory":
        p.mkdir()
        return str(p), None, "is a directory"
    if kind == "text":
        p.write_text("seed,success\n0,1\n")
        return str(p), p, "not a SQLite database"
    if kind == "garbage":
        p.write_bytes(np.random.default_rng(3).bytes(20_000))
        return str(p), p, "not a SQLite database"
    if kind == "truncated":
        full = _synthetic_db(tmp_path / "full.db", episodes=20, steps=400)
        data = full.read_bytes()
        p.write_bytes(data[: len(data) // 2])
        return str(p), p, "truncated or corrupt"
    if kind == "empty-name":
        return "", None, "--db is empty"
    if kind == "postgresql-no-driver":
        return "postgresql://user:secret@127.0.0.1:1/db", None, "postgresql://user:***@127.0.0.1:1/db"
    if kind == "mysql":
        return "mysql://user@127.0.0.1:1/db", None, "mysql"
    if kind == "unknown-dialect":
        return "nosuchdialect://host/db", None, "nosuchdialect"
    if kind == "fifo":
        os.mkfifo(p)
        return str(p), None, "not a regular file"
    raise AssertionError(kind)


DB_KINDS = ["directory", "text", "garbage", "truncated", "empty-name", "postgresql-no-driver", "mysql", "unknown-dialect", "fifo"]
DB_COMMANDS = {
    "frontier": ["frontier", "--episodes", "1", "--workers", "1", "--quiet"],
    "db info": ["db", "info"],
    "report": ["report"],
    "db upgrade": ["db", "upgrade"],
    "sql": ["sql", "SELECT 1"],
}


@pytest.mark.parametrize("command", list(DB_COMMANDS))
@pytest.mark.parametrize("kind", DB_KINDS)
def test_unusable_database_gives_one_clean_line_and_is_untouched(tmp_path, kind, command):
    value, keep, needle = _bad_db(kind, tmp_path)
    before = _digest(keep) if keep else None
    _assert_clean_error(*_cli(*DB_COMMANDS[command], "--db", value), needle)
    if keep:
        assert _digest(keep) == before
        assert _side_files(keep) == []


def test_report_out_at_a_file_or_under_one(tmp_path):
    db = _synthetic_db(tmp_path / "r.db")
    f = tmp_path / "a_file"
    f.write_text("x")
    _assert_clean_error(*_cli("report", "--db", db, "--out", f), "is not a directory")
    _assert_clean_error(*_cli("report", "--db", db, "--out", f / "sub"), "is not a directory")
    _assert_clean_error(*_cli("report", "--db", db, "--out", "/dev/full"), "is not a directory")
    assert f.read_text() == "x"


def _private_mount(script: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """Run ``script`` with sh in a private mount namespace (mounts vanish with it); skip where not allowed."""
    base = ["unshare", "--mount"] if os.geteuid() == 0 else ["unshare", "--user", "--map-root-user", "--mount"]
    probe = tmp_path / "probe_mnt"
    probe.mkdir(exist_ok=True)
    try:
        ok = subprocess.run([*base, "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs {probe}"], capture_output=True, timeout=30)
    except (FileNotFoundError, subprocess.TimeoutExpired):
        pytest.skip("unshare is not available")
    if ok.returncode != 0:
        pytest.skip(f"cannot mount in a private namespace here: {ok.stderr.decode().strip()}")
    env = dict(_env(), PY=sys.executable)
    return subprocess.run([*base, "sh", "-c", script], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)


def test_disk_full_while_recording_is_one_clean_line_and_the_database_stays_whole(tmp_path, short_workcell):
    m = tmp_path / "small"
    m.mkdir()
    saved = tmp_path / "saved"
    saved.mkdir()
    script = f"""
set -u
mount -t tmpfs -o size=512k tmpfs {m}
"$PY" -m twoterm_cli db upgrade --db {m}/x.db > /dev/null || exit 90
dd if=/dev/zero of={m}/fill bs=4k 2>/dev/null
truncate -s -160k {m}/fill
"$PY" -m twoterm_cli frontier --margins 20 --episodes 40 --workers 1 --workcell {short_workcell} --quiet --db {m}/x.db > {saved}/out 2> {saved}/err
echo $? > {saved}/rc
"$PY" -m twoterm_cli report --db {m}/x.db --out {m}/report > /dev/null 2> {saved}/report_err
echo $? > {saved}/report_rc
cp {m}/x.db {saved}/x.db
[ -e {m}/x.db-wal ] && cp {m}/x.db-wal {saved}/x.db-wal
exit 0
"""
    r = _private_mount(script, tmp_path)
    assert r.returncode == 0, r.stderr
    err = (saved / "err").read_text()
    assert (saved / "rc").read_text().strip() == "2", err
    assert "Traceback" not in err and err.strip().startswith("error: ") and "disk is full" in err
    assert "episodes finished before it are saved" in err
    assert len(err.strip().splitlines()) == 1
    # The disk filled mid-run: what finished before is stored, every stored
    # episode is whole, and the one being written when it filled is absent.
    assert 1 <= _check_whole(saved / "x.db") < 80
    report_err = (saved / "report_err").read_text()
    if (saved / "report_rc").read_text().strip() != "0":  # no episodes stored, or no room for the report files
        assert "Traceback" not in report_err and report_err.startswith("error: "), report_err


def test_readonly_filesystem_still_readable_and_writers_refused_cleanly(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    db = _synthetic_db(ro / "study.db")
    before = _digest(db)
    o = tmp_path / "outputs"
    o.mkdir()
    py = '"$PY" -m twoterm_cli'
    script = f"""
mount --bind {ro} {ro} && mount -o remount,ro,bind {ro} || exit 90
touch {ro}/probe 2>/dev/null && exit 91
{py} report --db {db} > {o}/report 2>&1; echo $? >> {o}/report
{py} db info --db {db} > {o}/info 2>&1; echo $? >> {o}/info
{py} sql "SELECT COUNT(*) AS n FROM episodes" --db {db} --format csv > {o}/sql 2>&1; echo $? >> {o}/sql
{py} frontier --episodes 1 --db {db} > {o}/frontier 2>&1; echo $? >> {o}/frontier
{py} db upgrade --db {db} > {o}/upgrade 2>&1; echo $? >> {o}/upgrade
{py} report --db {db} --out {ro}/report > {o}/out 2>&1; echo $? >> {o}/out
exit 0
"""
    r = _private_mount(script, tmp_path)
    assert r.returncode == 0, (r.returncode, r.stderr)

    def result(name):
        *lines, rc = (o / name).read_text().rstrip("\n").split("\n")
        return int(rc), "\n".join(lines)

    rc, text = result("report")
    assert rc == 0 and "Predicate-margin frontier" in text, text
    rc, text = result("info")
    assert rc == 0 and "current" in text and "episodes" in text, text
    rc, text = result("sql")
    assert rc == 0 and text.splitlines() == ["n", "8"], text
    for name, needle in (("frontier", "not writable"), ("upgrade", "not writable"), ("out", "Read-only file system")):
        rc, text = result(name)
        assert rc == 2 and "Traceback" not in text and needle in text, text
    assert _digest(db) == before and _side_files(db) == []


# -- 4. Rich markup injection --------------------------------------------------------------

def test_user_input_in_errors_prints_literally():
    code, out, exc = _cli("workcells", "show", "[/x]")
    _assert_clean_error(code, out, exc, "'[/x]'")
    code, out, exc = _cli("frontier", "-w", "[/x]", "--quiet")
    _assert_clean_error(code, out, exc, "'[/x]'")
    code, out, exc = _cli("frontier", "-w", "[bold red]x[/]", "--quiet")
    _assert_clean_error(code, out, exc, "'[bold red]x[/]'")


def test_sql_values_print_literally(tmp_path):
    db = _synthetic_db(tmp_path / "m.db")
    code, out, exc = _cli("sql", "SELECT '[/x]' AS a, '[bold red]x[/]' AS b, 'x\\' AS c, ':smile:' AS d", "--db", db, "--format", "table")
    assert code == 0, (out, exc)
    assert "[/x]" in out and "[bold red]x[/]" in out and "x\\ " in out and ":smile:" in out


def test_workcell_text_and_error_brackets_print_literally(tmp_path):
    from twoterm_cli._resources import workcells_dir

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    odd = tmp_path / "odd.toml"
    odd.write_text(re.sub(r'description = ".*"', 'description = "a [/oops] and [bold red]x[/] bench"', text))
    code, out, exc = _cli("workcells", "show", odd)
    assert code == 0, (out, exc)
    assert "a [/oops] and [bold red]x[/] bench" in out
    code, out, _ = _cli("workcells", "show", odd, "--json")
    assert code == 0 and "[/oops]" in out
    # The library's own message names the TOML syntax "[[module]]"; it must survive printing.
    nomod = tmp_path / "nomod.toml"
    nomod.write_text(text.split("[[module]]")[0].replace("max_steps = 300", "max_steps = 300\nmodule = []"))
    _assert_clean_error(*_cli("workcells", "show", nomod), "[[module]]")


def test_report_tables_print_stored_labels_literally(tmp_path):
    db = _synthetic_db(tmp_path / "lbl.db", workcell="[/x] :smile:")
    code, out, exc = _cli("report", "--db", db, "--out", tmp_path / ":x: [b]out")
    assert code == 0, (out, exc)
    assert "Predicate-margin frontier on [/x] :smile:" in out and ":x: [b]out" in out


# -- 5. a refused database is not modified ------------------------------------------------

def _foreign(path: Path, journal: str) -> Path:
    c = sqlite3.connect(path)
    c.execute(f"PRAGMA journal_mode={journal}")
    c.execute("CREATE TABLE samples(id INTEGER PRIMARY KEY, value REAL)")
    c.executemany("INSERT INTO samples(value) VALUES (?)", [(i / 7,) for i in range(100)])
    c.commit()
    c.close()
    return path


@pytest.mark.parametrize("journal", ["delete", "wal"])
def test_foreign_database_refused_unchanged_and_readable(tmp_path, journal):
    db = _foreign(tmp_path / "theirs.db", journal)
    before = _digest(db)
    _assert_clean_error(*_cli("frontier", "--episodes", 1, "--workers", 1, "--quiet", "--db", db), "not a twoterm database")
    _assert_clean_error(*_cli("report", "--db", db), "not a twoterm database")
    _assert_clean_error(*_cli("db", "upgrade", "--db", db), "not a twoterm database", "--force")
    code, out, _ = _cli("db", "info", "--db", db)
    assert code == 0 and "not a twoterm database" in out, out
    code, out, _ = _cli("sql", "SELECT COUNT(*) FROM samples", "--db", db, "--format", "csv")
    assert code == 0 and out.splitlines()[-1] == "100", out
    assert _digest(db) == before and _side_files(db) == []
    c = sqlite3.connect(db)
    assert c.execute("PRAGMA journal_mode").fetchone()[0] == journal  # db info did not switch it to WAL
    c.close()
    # Forced, twoterm's tables go beside the others, which stay as they were.
    code, out, _ = _cli("db", "upgrade", "--db", db, "--force")
    assert code == 0, out
    c = sqlite3.connect(db)
    assert c.execute("SELECT COUNT(*) FROM samples").fetchone()[0] == 100
    assert c.execute("SELECT version_num FROM alembic_version").fetchone()[0] == head_revision()
    c.close()


@pytest.mark.parametrize("kind", ["outdated", "newer", "unstamped"])
def test_refused_twoterm_database_is_not_modified(tmp_path, kind):
    import shutil

    db = tmp_path / f"{kind}.db"
    if kind == "outdated":
        shutil.copy(HERE / "fixtures" / "twoterm_rev0001.db", db)
        needle = "twoterm db upgrade"
    else:
        _synthetic_db(db)
        c = sqlite3.connect(db)
        if kind == "newer":
            c.execute("UPDATE alembic_version SET version_num = '9999'")
            needle = "9999"
        else:
            c.execute("DROP TABLE alembic_version")
            needle = "no twoterm schema revision"
        c.commit()
        c.execute("PRAGMA journal_mode=DELETE")
        c.close()
    before = _digest(db)
    _assert_clean_error(*_cli("frontier", "--episodes", 1, "--workers", 1, "--quiet", "--db", db), needle)
    _assert_clean_error(*_cli("report", "--db", db), needle)
    if kind != "outdated":
        _assert_clean_error(*_cli("db", "upgrade", "--db", db))
    assert _cli("db", "info", "--db", db)[0] == 0
    assert _digest(db) == before and _side_files(db) == []
    c = sqlite3.connect(db)
    assert c.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    c.close()


def test_reading_commands_leave_no_wal_files(tmp_path):
    db = _synthetic_db(tmp_path / "clean.db")
    assert _side_files(db) == []
    before = _digest(db)
    assert _cli("report", "--db", db)[0] == 0
    assert _cli("db", "info", "--db", db)[0] == 0
    assert _cli("sql", "SELECT COUNT(*) FROM steps", "--db", db)[0] == 0
    assert _side_files(db) == [] and _digest(db) == before


def test_stale_run_check_uses_process_start_time():
    from twoterm_cli.store.store import _process_alive, _process_start

    me = _process_start(os.getpid())
    if me is None:
        pytest.skip("no /proc here")
    assert abs((datetime.utcnow() - me).total_seconds()) < 24 * 3600
    assert _process_alive(os.getpid(), me)
    assert not _process_alive(os.getpid(), datetime(2000, 1, 1))
