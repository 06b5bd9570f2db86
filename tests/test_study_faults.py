"""Faults at study scale (issue 28, item 4): `twoterm study` killed again and again, resumed each time, ends exactly
where an uninterrupted study ends: every stored column of every episode and step, and every report file.

A tiny protocol (one frontier, two margins, 6 seeds, 40 steps, 2 workers) keeps it short. The kills: SIGKILL to the
parent during the run, SIGKILL to a worker during the run, and SIGKILL to the parent while it writes the report,
at moments drawn from a seeded generator.
"""

import hashlib
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _procs import child_env
from test_reliability import _children, _episodes as _count

PROTOCOL = """
name = "tiny"
episodes = 6
[[experiment]]
name = "f"
kind = "frontier"
workcells = ["frontier_bench"]
predicate = "conjunctive"
margins_mm = [10, 20]
"""
ARGS = ["--workers", 2, "--max-steps", 40, "--quiet"]
#: Columns that say when or by which process a row was written, not what it holds. inherited_steps says how many
#: leading steps were simulated for another arm of the same trunk: a resumed run simulates what is left with other
#: company (or none), so it counts differently while every step it stores is the same.
NOT_CONTENT = {"id", "run_id", "wall_s", "episode_id", "arm_id", "inherited_steps"}


def _study(tmp, db, out):
    return subprocess.Popen([sys.executable, "-m", "twoterm_cli", "study", str(tmp / "tiny.toml"), "--db", str(db), "--out", str(out),
                             *map(str, ARGS)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=child_env(),
                            cwd=tmp)


def _dump(db) -> dict:
    """Every stored column of every episode, step and clearance, keyed by (arm's config hash, seed), ids and times left out."""
    c = sqlite3.connect(db)
    cols = {t: [r[1] for r in c.execute(f"PRAGMA table_info({t})") if r[1] not in NOT_CONTENT]
            for t in ("episodes", "steps", "step_clearances")}
    out = {}
    for eid, h, seed in c.execute("SELECT e.id, a.config_hash, e.seed FROM episodes e JOIN arms a ON a.id = e.arm_id"):
        key = (h, seed)
        assert key not in out  # no (arm, seed) twice
        out[key] = (
            c.execute(f"SELECT {', '.join(cols['episodes'])} FROM episodes WHERE id = ?", (eid,)).fetchone(),
            c.execute(f"SELECT {', '.join(cols['steps'])} FROM steps WHERE episode_id = ? ORDER BY t", (eid,)).fetchall(),
            c.execute(f"SELECT {', '.join(cols['step_clearances'])} FROM step_clearances WHERE episode_id = ?"
                      " ORDER BY t, module, terminal", (eid,)).fetchall(),
        )
    c.close()
    return out


def _report(d: Path) -> dict:
    files = {}
    for p in sorted(d.iterdir()):
        if p.name == "provenance.json":  # a resumed study has one run row per invocation, each with its provenance
            continue
        data = p.read_bytes()
        if p.name == "index.html":  # the page names the run that wrote it and lists the runs; the rest must match byte for byte
            data = re.sub(rb"\(run \d+\)", b"(run N)", data)
            data = re.sub(rb'<section id="provenance">.*?</section>', b"", data, flags=re.S)
        files[p.name] = hashlib.sha256(data).hexdigest()
    return files


@pytest.mark.slow
def test_study_killed_at_random_moments_resumes_to_the_uninterrupted_result(tmp_path):
    (tmp_path / "tiny.toml").write_text(PROTOCOL)
    ref = _study(tmp_path, tmp_path / "ref.db", tmp_path / "ref_report")
    assert ref.wait(timeout=600) == 0, ref.stderr.read()
    total = _count(tmp_path / "ref.db")
    assert total == 18  # 3 arms x 6 seeds

    rng = np.random.default_rng(28)
    db, out = tmp_path / "cut.db", tmp_path / "cut_report"
    plan = ["parent", "worker", "parent", "worker", "report"]
    kills = []
    for what in plan:
        if what != "report" and _count(db) >= total:
            continue  # every episode is stored: nothing left to cut but the report
        p = _study(tmp_path, db, out)
        before = _count(db)
        target = before + int(rng.integers(1, 4))
        t0 = time.time()
        hit = False
        while time.time() - t0 < 300 and p.poll() is None:
            if what == "report":
                if any(x.name.startswith(".cut_report.new-") for x in tmp_path.iterdir()):
                    time.sleep(float(rng.uniform(0, 0.5)))
                    os.kill(p.pid, signal.SIGKILL)
                    hit = True
                    break
            elif _count(db) >= min(target, total - 1):
                workers = _children(p.pid)
                victim = p.pid if what == "parent" or not workers else int(rng.choice(workers))
                os.kill(victim, signal.SIGKILL)
                hit = True
                break
            time.sleep(0.05)
        _, err = p.communicate(timeout=300)
        kills.append((what, before, _count(db), hit, p.returncode))
        assert "Traceback" not in err, err
        # Workers die with the parent; a killed worker stops the run with one line.
        if p.returncode not in (-signal.SIGKILL,):
            assert len([x for x in err.splitlines() if x.strip()]) <= 1, err
    # Resume until done (a killed worker's run, or a kill after the last episode, leaves the rest to this).
    for _ in range(3):
        p = _study(tmp_path, db, out)
        _, err = p.communicate(timeout=600)
        if p.returncode == 0:
            break
    assert p.returncode == 0, err
    # How many episodes land before a kill is the machine's timing: on idle cores the run can store every
    # episode by the second or third kill. At least three kills hit, the report's among them.
    assert sum(1 for k in kills if k[3]) >= 3 and kills[-1][0] == "report" and kills[-1][3], kills

    a, b = _dump(tmp_path / "ref.db"), _dump(db)
    assert len(a) == total and sorted(a) == sorted(b)  # no (arm, seed) missing or twice
    for key in a:
        assert a[key] == b[key], key
    assert _report(tmp_path / "ref_report") == _report(out)
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".cut_report.")]
