"""The PostgreSQL server stopped and restarted during a run (issue 28, item 4): the command stops with one line (or
carries on), and the same command resumes to the rows an undisturbed run stores."""

import signal
import subprocess
import sys
import time

import pytest

from _procs import child_env
from test_study_faults import NOT_CONTENT

ARGS = ["frontier", "--predicate", "conj", "--margins", "10,20", "--episodes", 6, "--workers", 1, "--max-steps", 40, "--quiet"]


def _frontier(url):
    return subprocess.Popen([sys.executable, "-m", "twoterm_cli", *map(str, ARGS), "--db", url], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=child_env())


def _psycopg_args(url):
    from sqlalchemy.engine import make_url

    u = make_url(url)
    return dict(host=u.host, port=u.port, user=u.username, dbname=u.database)


def _count(url) -> int:
    import psycopg

    try:
        with psycopg.connect(**_psycopg_args(url), connect_timeout=2) as c:
            return c.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
    except psycopg.Error:
        return 0


def _dump(url) -> dict:
    import psycopg

    out = {}
    with psycopg.connect(**_psycopg_args(url)) as c:
        cols = {t: [r[0] for r in c.execute("SELECT column_name FROM information_schema.columns WHERE table_name = %s"
                                            " ORDER BY ordinal_position", (t,)) if r[0] not in NOT_CONTENT]
                for t in ("episodes", "steps", "step_clearances")}
        for eid, h, seed in c.execute("SELECT e.id, a.config_hash, e.seed FROM episodes e JOIN arms a ON a.id = e.arm_id").fetchall():
            assert (h, seed) not in out
            out[(h, seed)] = (
                c.execute(f"SELECT {', '.join(cols['episodes'])} FROM episodes WHERE id = %s", (eid,)).fetchone(),
                c.execute(f"SELECT {', '.join(cols['steps'])} FROM steps WHERE episode_id = %s ORDER BY t", (eid,)).fetchall(),
                c.execute(f"SELECT {', '.join(cols['step_clearances'])} FROM step_clearances WHERE episode_id = %s"
                          " ORDER BY t, module, terminal", (eid,)).fetchall(),
            )
    return out


def _restart(server):
    opts = (f"-c listen_addresses=127.0.0.1 -c port={server.port} -c unix_socket_directories={server.dir}"
            " -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=150")
    server._run("pg_ctl", "-D", str(server.data), "-l", str(server.dir / "log"), "-o", opts, "-w", "-t", "60", "start")


@pytest.mark.slow
def test_server_stopped_and_restarted_during_a_run(postgres_server):
    ref_url, url = postgres_server.new_database("ref"), postgres_server.new_database("cut")
    ref = _frontier(ref_url)
    _, err = ref.communicate(timeout=600)
    assert ref.returncode == 0, err
    total = _count(ref_url)
    assert total == 18

    p = _frontier(url)
    t0 = time.time()
    while time.time() - t0 < 300 and p.poll() is None and _count(url) < 3:
        time.sleep(0.1)
    assert p.poll() is None, p.communicate()
    postgres_server._run("pg_ctl", "-D", str(postgres_server.data), "-m", "immediate", "-w", "stop")
    try:
        _, err = p.communicate(timeout=180)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
        _restart(postgres_server)
    print(f"while the server was down: exit {p.returncode}, stderr {err.strip()!r}")
    assert "Traceback" not in err, err
    if p.returncode != 0:  # it stopped: one line saying why
        lines = [x for x in err.splitlines() if x.strip()]
        assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), (p.returncode, err)
    again = _frontier(url)
    out, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    a, b = _dump(ref_url), _dump(url)
    assert sorted(a) == sorted(b) and len(a) == total
    for k in a:
        assert a[k] == b[k], k
