"""Experiment commands end to end on a short workcell: rows, tables, shared seeds, resume, workers, bad input."""

import hashlib
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from twoterm_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def short_workcell(tmp_path_factory):
    from twoterm_cli._resources import workcells_dir

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    p = tmp_path_factory.mktemp("wc") / "short_bench.toml"
    p.write_text(text.replace('name = "frontier_bench"', 'name = "short_bench"').replace("max_steps = 300", "max_steps = 40"))
    return str(p)


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


def _rows(db):
    """Return episode and step content keyed by (arm config hash, seed), independent of row ids and order."""
    c = sqlite3.connect(db)
    eps = {}
    for h, seed, status, succ, steps, interv, tight, eid in c.execute(
        "SELECT a.config_hash, e.seed, e.status, e.success, e.steps, e.interventions, e.tightest_clearance_m, e.id"
        " FROM episodes e JOIN arms a ON a.id = e.arm_id"
    ):
        dig = hashlib.sha256()
        for row in c.execute("SELECT t, payload_x_m, payload_y_m, payload_z_m, rejected, fallback, slack_m, cmd_dx, exec_dx, exec_dz"
                             " FROM steps WHERE episode_id = ? ORDER BY t", (eid,)):
            dig.update(repr(row).encode())
        for row in c.execute("SELECT t, module, terminal, true_m, seen_m FROM step_clearances WHERE episode_id = ? ORDER BY t, module, terminal", (eid,)):
            dig.update(repr(row).encode())
        eps[(h, seed)] = (status, succ, steps, interv, tight, dig.hexdigest())
    c.close()
    return eps


def test_frontier_end_to_end(tmp_path, short_workcell):
    db = tmp_path / "f.db"
    code, out = _cli("frontier", "--predicate", "conj", "--margins", "10,20", "--episodes", 3, "--workers", 1,
                     "--workcell", short_workcell, "--db", db, "--quiet")
    assert code == 0, out
    assert "Predicate-margin frontier on short_bench" in out and "Conjunctive" in out and "No filter" in out
    assert "matched episodes: 3" in out
    c = sqlite3.connect(db)
    arms = c.execute("SELECT predicate, margin_m FROM arms ORDER BY id").fetchall()
    assert arms == [("none", None), ("conjunctive", 0.01), ("conjunctive", 0.02)]
    seeds = c.execute("SELECT arm_id, GROUP_CONCAT(seed) FROM (SELECT * FROM episodes ORDER BY seed) GROUP BY arm_id").fetchall()
    assert [s for _, s in seeds] == ["0,1,2"] * 3  # matched seeds
    assert c.execute("SELECT COUNT(*) FROM steps").fetchone()[0] == 9 * 40
    assert c.execute("SELECT COUNT(*) FROM step_clearances").fetchone()[0] == 9 * 40 * 2
    assert c.execute("SELECT status FROM runs").fetchall() == [("finished",)]
    # Running the same command again adds nothing.
    code, out = _cli("frontier", "--predicate", "conj", "--margins", "10,20", "--episodes", 3, "--workers", 1,
                     "--workcell", short_workcell, "--db", db, "--quiet")
    assert code == 0 and "0 episodes added" in out
    assert c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 9


@pytest.mark.parametrize("command,args,title,narms", [
    ("reach", [], "Hazard reachability", 1),
    ("occupancy", ["--margins", "20,40"], "Excess-region occupancy", 1),
    ("fallback", ["--predicate", "composite", "--margin", 20, "--floor", 5, "--fallbacks", "hold,retreat,barrier"], "Fallback strategies", 4),
    ("noise", ["--predicate", "two-site", "--margin", 10, "--terminal-sigma", 5, "--payload-sigma", 10], "Sensitivity to standing errors", 4),
])
def test_other_commands_end_to_end(tmp_path, short_workcell, command, args, title, narms):
    db = tmp_path / "c.db"
    code, out = _cli(command, *args, "--episodes", 2, "--workers", 1, "--workcell", short_workcell, "--db", db, "--quiet")
    assert code == 0, out
    assert title in out
    c = sqlite3.connect(db)
    assert c.execute("SELECT COUNT(*) FROM arms").fetchone()[0] == narms
    assert c.execute("SELECT COUNT(*) FROM episodes WHERE status = 'ok'").fetchone()[0] == 2 * narms
    if command == "occupancy":
        rows = c.execute("SELECT predicate, margin_m, COUNT(*) FROM predicate_activations GROUP BY predicate, margin_m").fetchall()
        from twoterm_cli.filter.registry import occupancy_predicates

        assert len(rows) == len(occupancy_predicates()) * 2 and all(n == 2 for *_, n in rows)
    if command == "noise":
        kinds = sorted(r[0] for r in c.execute("SELECT noise_kind FROM arms"))
        assert kinds == ["none", "none", "payload", "terminal"]
        # The filter saw biased clearances; hazard is scored on the true ones.
        assert c.execute("SELECT COUNT(*) FROM step_clearances k JOIN episodes e ON e.id = k.episode_id JOIN arms a ON a.id = e.arm_id"
                         " WHERE a.noise_kind = 'terminal' AND k.seen_m != k.true_m").fetchone()[0] > 0


def test_one_and_two_workers_identical(tmp_path, short_workcell):
    args = ["frontier", "--predicate", "two-site", "--margins", "15", "--episodes", 3, "--workcell", short_workcell, "--quiet"]
    assert _cli(*args, "--workers", 1, "--db", tmp_path / "one.db")[0] == 0
    assert _cli(*args, "--workers", 2, "--db", tmp_path / "two.db")[0] == 0
    one, two = _rows(tmp_path / "one.db"), _rows(tmp_path / "two.db")
    assert one == two and len(one) == 6


def _interactive():
    # A background job inherits SIGINT ignored, and Python then installs no
    # Ctrl-C handler; restore the default, as in a terminal.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(args, cwd):
    # cwd outside the checkout, so the installed package runs, as a user's would.
    return subprocess.Popen([sys.executable, "-m", "twoterm_cli", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ), cwd=cwd, preexec_fn=_interactive)


def _wait_for_episodes(db, n, proc, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if proc.poll() is not None:
            return False
        try:
            c = sqlite3.connect(db)
            k = c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
            c.close()
            if k >= n:
                return True
        except sqlite3.OperationalError:
            pass
        time.sleep(0.2)
    return False


def _children(pid):
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(x) for x in (task / "children").read_text().split()]
    return out


@pytest.mark.parametrize("how", ["parent", "worker"])
def test_interrupted_run_resumes_to_the_same_rows(tmp_path, short_workcell, how):
    # Enough episodes that the run is still going when the signal arrives.
    args = ["frontier", "--predicate", "conj", "--margins", "20", "--episodes", 12, "--workers", 2, "--workcell", short_workcell, "--quiet"]
    ref = tmp_path / "ref.db"
    assert _cli(*args, "--db", ref)[0] == 0
    db = tmp_path / "cut.db"
    p = _spawn([*args, "--db", db], tmp_path)
    assert _wait_for_episodes(db, 2, p), p.communicate()
    if how == "parent":
        p.send_signal(signal.SIGINT)  # Ctrl-C
    else:
        os.kill(_children(p.pid)[0], signal.SIGKILL)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "run the same command again" in err
    c = sqlite3.connect(db)
    partial = c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
    assert 2 <= partial < 24
    assert c.execute("SELECT status FROM runs").fetchall() == [("interrupted",)]
    c.close()
    code, out = _cli(*args, "--db", db)
    assert code == 0, out
    assert _rows(db) == _rows(ref)


BAD = [
    (["frontier", "--predicate", "conjuntive"], "did you mean"),
    (["frontier", "--fallback", "retret"], "did you mean"),
    (["frontier", "--margins", "0,10"], "--margins"),
    (["frontier", "--margins", "-5"], "--margins"),
    (["frontier", "--predicate", "composite", "--margins", "10", "--floor", "20"], "exceeds the margin"),
    (["frontier", "--predicate", "conj", "--margins", "10", "--floor", "5"], "only to --predicate composite"),
    (["frontier", "--episodes", "0"], "--episodes"),
    (["frontier", "--workers", "0"], "--workers"),
    (["frontier", "--workcell", "nosuchbench"], "unknown workcell"),
    (["frontier", "--allowance", "-1"], "--allowance"),
    (["reach", "--policy", "scriptd"], "did you mean"),
    (["fallback", "--fallbacks", "hold,nope"], "unknown fallback"),
    (["fallback", "--alpha", "1.5"], "--alpha"),
    (["noise", "--terminal-sigma", "0"], "sigma"),
]


@pytest.mark.parametrize("args,message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_exit_2_and_database_untouched(tmp_path, args, message):
    db = tmp_path / "bad.db"
    r = CliRunner().invoke(app, [*args, "--db", str(db), "--quiet"])
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert not db.exists()


def test_bad_workcell_file_and_db_directories(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n")
    r = CliRunner().invoke(app, ["reach", "--workcell", str(bad), "--db", str(tmp_path / "x.db")])
    assert r.exit_code == 2 and "bad.toml" in r.output and not (tmp_path / "x.db").exists()
    r = CliRunner().invoke(app, ["reach", "--episodes", "1", "--db", str(tmp_path / "missing" / "x.db")])
    assert r.exit_code == 2 and "does not exist" in r.output
