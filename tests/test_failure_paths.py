"""Every way a command can end, run as the real console script (issue 28, item 2).

A reader that goes away (``| head``) ends the command quietly (exit 141, the
status ``cat`` gets, nothing on stderr); Ctrl-C before a run, during one and
during a report is exit 130 and one line; an exception that is not twoterm's
own is one line saying it is a bug in twoterm (the traceback only under
``TWOTERM_DEBUG=1`` or ``--debug``). Real processes, real pipes and signals.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.store import open_store

from _procs import child_env
from _synthetic import synthetic_record

#: The console script's entry point, run as ``python -m twoterm_cli``; the installed ``twoterm`` script calls the same main.
CLI = [sys.executable, "-m", "twoterm_cli"]


def _db(path: Path, episodes: int = 4, steps: int = 50) -> Path:
    store = open_store(path)
    run = store.start_run("x", [])
    for arm in (ArmConfig(workcell="frontier_bench", policy="scripted"),
                ArmConfig(workcell="frontier_bench", policy="scripted", predicate="conjunctive", margin_m=0.02, fallback="retreat")):
        a = store.arm_id(arm)
        for seed in range(episodes):
            store.record(run, a, synthetic_record(seed, steps=steps, tightest=0.01 * (seed + 1)))
    store.finish_run(run)
    store.engine.dispose()
    return path


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    """A database whose every command's output is larger than a pipe holds (64 KiB)."""
    return _db(tmp_path_factory.mktemp("fp") / "big.db", episodes=40, steps=300)


def _piped(args, reader="head -1", cwd=None):
    """Run ``twoterm ARGS | READER`` through a shell; return (twoterm's status, its stderr)."""
    cmd = " ".join(map(_q, [*CLI, *map(str, args)]))
    script = f"{cmd} 2> err | {reader} > /dev/null; echo ${{PIPESTATUS[0]}} > rc"
    subprocess.run(["bash", "-c", script], cwd=cwd, env=child_env(), timeout=300, check=True)
    return int((Path(cwd) / "rc").read_text()), (Path(cwd) / "err").read_text()


def _q(s: str) -> str:
    import shlex

    return shlex.quote(s)


PIPED = [["frontier", "--help"], ["study", "--help"], ["--help"]]


@pytest.mark.parametrize("args", PIPED, ids=[" ".join(a) for a in PIPED])
def test_help_into_head_ends_quietly(tmp_path, args):
    rc, err = _piped(args, cwd=tmp_path)
    assert rc in (0, 141) and err == "", (rc, err)


READERS = [("sql-csv", "head -1"), ("sql-csv", "grep -m1 ."), ("sql-csv", "head -c 10"), ("sql-table", "head -1"),
           ("sql-json", "head -1"), ("report", "head -1"), ("db info", "head -1"), ("workcells show", "head -1")]


@pytest.mark.parametrize("command,reader", READERS, ids=[f"{c} | {r}" for c, r in READERS])
def test_commands_into_a_reader_that_leaves_end_quietly(tmp_path, big, command, reader):
    args = {
        "sql-csv": ["sql", "SELECT * FROM steps", "--db", big],
        "sql-table": ["sql", "SELECT * FROM steps", "--db", big, "--format", "table"],
        "sql-json": ["sql", "SELECT * FROM steps", "--db", big, "--format", "json"],
        "report": ["report", "--db", big, "--out", tmp_path / "rep"],
        "db info": ["db", "info", "--db", big],
        "workcells show": ["workcells", "show", "frontier_bench"],
    }[command]
    rc, err = _piped(args, reader, cwd=tmp_path)
    assert rc in (0, 141) and err == "", (rc, err)


# The console script's main, after a marker line on stderr: a signal sent after the marker reaches the entry point, not
# the interpreter's own start-up (Ctrl-C there, before the entry point runs, is Python's to report).
_READY = ("import sys; from twoterm_cli.__main__ import main; sys.argv[0] = 'twoterm';"
          " sys.stderr.write('ready\\n'); sys.stderr.flush(); main()")


def _spawn(args, cwd, env=None):
    def interactive():
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen([sys.executable, "-c", _READY, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env or child_env(), cwd=cwd, preexec_fn=interactive)
    assert p.stderr.readline() == "ready\n"
    return p


def _one_line(err: str) -> str:
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("delay", [0.02, 0.3, 1.5, 4.0])
def test_ctrl_c_before_the_run_starts_is_one_line_and_130(tmp_path, delay):
    # While Python imports the command line, while it parses, while it builds the simulation: before any episode runs.
    p = _spawn(["frontier", "--episodes", 2, "--workers", 1, "--quiet", "--db", tmp_path / "x.db"], tmp_path)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    if p.returncode == 0:
        pytest.skip("the run finished before the signal")  # not expected at these delays on a 2-episode run of 300 steps
    assert p.returncode == 130, err
    assert _one_line(err).startswith("interrupted:"), err


def test_ctrl_c_during_a_run_is_one_line_and_130(tmp_path):
    db = tmp_path / "run.db"
    p = _spawn(["frontier", "--margins", "10,20", "--episodes", 30, "--workers", 1, "--quiet", "--db", db, "--max-steps", 60], tmp_path)
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        if db.exists() and os.path.getsize(db) > 0:
            import sqlite3

            try:
                c = sqlite3.connect(db)
                if c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] >= 1:
                    c.close()
                    break
                c.close()
            except sqlite3.OperationalError:
                pass
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert _one_line(err).startswith("interrupted:"), err


@pytest.fixture(scope="module")
def report_s(big, tmp_path_factory):
    """How long the whole report on ``big`` takes here, from the entry point on: the faster of two runs (the first
    also warms the caches, and this host's speed varies up to 3x)."""
    times = []
    for _ in range(2):
        where = tmp_path_factory.mktemp("whole")
        p = _spawn(["report", "--db", big, "--out", where / "rep"], where)
        t0 = time.perf_counter()
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        times.append(time.perf_counter() - t0)
    return min(times)


@pytest.mark.parametrize("share", [0.1, 0.3, 0.5])
def test_ctrl_c_during_a_report_is_one_line_and_130(tmp_path, big, report_s, share):
    # At a share of the whole report's time (the database, the tables, the figures), not a fixed delay that a
    # fast host's report finishes within.
    p = _spawn(["report", "--db", big, "--out", tmp_path / "rep"], tmp_path)
    time.sleep(share * report_s)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    if p.returncode == 0:
        pytest.skip("the report finished before the signal")
    assert p.returncode == 130, err
    assert _one_line(err).startswith("interrupted:"), err


# An unexpected exception: a fault planted in one library function by a wrapper script (the installed code is unchanged).
_PLANT = """
import sys
import twoterm_cli.cli.power as p
def broken(*a, **k):
    raise ZeroDivisionError("planted fault")
p.sample_size = broken
from twoterm_cli.__main__ import main
sys.argv = ["twoterm", *sys.argv[1:]]
main()
"""


def _planted(args, env=None):
    return subprocess.run([sys.executable, "-c", _PLANT, *args], capture_output=True, text=True, env=env or child_env(), timeout=120)


def test_an_unexpected_exception_is_one_line_saying_it_is_a_bug():
    r = _planted(["power", "--p-discordant", "0.3", "--difference", "0.1"])
    assert r.returncode == 1
    line = _one_line(r.stderr)
    assert "bug in twoterm" in line and "ZeroDivisionError: planted fault" in line and "TWOTERM_DEBUG=1" in line


@pytest.mark.parametrize("how", ["env", "flag"])
def test_the_traceback_shows_only_when_debugging(how):
    args = ["power", "--p-discordant", "0.3", "--difference", "0.1"]
    if how == "flag":
        r = _planted(["--debug", *args])
    else:
        r = _planted(args, env=dict(child_env(), TWOTERM_DEBUG="1"))
    assert r.returncode == 1
    assert "Traceback" in r.stderr and "ZeroDivisionError: planted fault" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: this is a bug in twoterm"), r.stderr


def test_usage_errors_and_twoterm_errors_keep_their_one_line():
    r = subprocess.run([*CLI, "frontier", "--no-such-option"], capture_output=True, text=True, env=child_env(), timeout=120)
    assert r.returncode == 2 and _one_line(r.stderr).startswith("error:")
    r = subprocess.run([*CLI, "power", "--p-discordant", "2", "--difference", "0.1"], capture_output=True, text=True,
                       env=child_env(), timeout=120)
    assert r.returncode == 2 and "--p-discordant" in _one_line(r.stderr)


def test_the_installed_script_calls_the_same_entry_point():
    import tomllib

    meta = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert meta["project"]["scripts"]["twoterm"] == "twoterm_cli.__main__:main"
