"""Provenance in every run (stored, shown, per resumed run) and `twoterm compare` on databases built by real runs."""

import csv
import importlib.metadata
import json
import shutil
import sqlite3
from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from twoterm import Settings, experiments, open_store, run_plan
from twoterm_cli.cli import app
from twoterm_cli.results.report.agreement import NoCommonArms, SchemaMismatch, compare_databases, holm
from twoterm_cli.store import ForeignDatabase, StoreError
from twoterm_cli.store.provenance import collect

HERE = Path(__file__).parent
EPISODES = 16  # enough discordant pairs for the exact test to reach p < 0.05 after Holm over 4 tests


def _run(db: Path, episodes: int = EPISODES, max_steps: int | None = None, seed_start: int = 0, provenance=None):
    # The frontier bench's own step cap is 300; the scripted policy finishes most seeds in 170-270 steps.
    s = Settings(workcells=("frontier_bench",), episodes=episodes, seed_start=seed_start, workers=1, backend="lean",
                 max_steps=max_steps)
    return run_plan(open_store(str(db)), experiments.frontier(s, "conjunctive", [0.020]), ["test"], provenance=provenance)


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.output


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    """A: a real run; same: the same run again; cap150 / cap250: the same arms with a lower step cap, stored under A's identity."""
    d = tmp_path_factory.mktemp("compare")
    _run(d / "a.db")
    _run(d / "same.db")
    for cap in (150, 250):
        path = d / f"cap{cap}.db"
        _run(path, max_steps=cap)
        _claim_identity(path, d / "a.db")
    return d


def _copy(src: Path, dst: Path) -> None:
    """Copy a SQLite database through SQLite's backup API: a file copy would miss what is still in its WAL."""
    with sqlite3.connect(src) as a, sqlite3.connect(dst) as b:
        a.backup(b)
    a.close()
    b.close()


def _claim_identity(path: Path, like: Path) -> None:
    """Give the arms of ``path`` the identity (hash and config) of ``like``'s arms with the same predicate.

    This is what a build whose simulator behaves differently looks like to
    compare: the same identity, different episodes. Here the difference is
    real physics with a lower step cap (episodes that needed more steps fail).
    """
    src = {p: (h, j) for p, h, j in sqlite3.connect(like).execute("SELECT predicate, config_hash, config_json FROM arms")}
    c = sqlite3.connect(path)
    for p, (h, j) in src.items():
        c.execute("UPDATE arms SET config_hash = ?, config_json = ? WHERE predicate = ?", (h, j, p))
    c.commit()
    c.close()


def test_provenance_is_stored_and_shown(dbs, tmp_path):
    row = sqlite3.connect(dbs / "a.db").execute(
        "SELECT package_version, git_commit, python_version, numpy_version, mujoco_version, robosuite_version, cpu_model, "
        "cpu_flags, numpy_simd, blas, os, executor, workers FROM runs").fetchall()
    assert len(row) == 1
    version, commit, py, np_v, mj, rs, cpu, flags, simd, blas, os_, executor, workers = row[0]
    assert np_v == importlib.metadata.version("numpy") and mj == importlib.metadata.version("mujoco")
    assert rs == importlib.metadata.version("robosuite") and py.count(".") == 2
    assert commit == "unknown" or len(commit.removesuffix("-dirty")) == 40
    assert (executor, workers) == ("local", 1) and cpu and os_ and blas
    if Path("/proc/cpuinfo").exists():
        assert flags != "unknown" and flags.split() == sorted(flags.split())
    assert simd.split() == sorted(simd.split())
    code, out = _cli("db", "info", "--db", dbs / "a.db")
    assert code == 0 and f"numpy {np_v}" in out and "runs 1: twoterm" in out and "different builds" not in out
    code, _ = _cli("report", "--db", dbs / "a.db", "--out", tmp_path / "rep")
    assert code == 0
    doc = json.loads((tmp_path / "rep" / "provenance.json").read_text())
    assert doc["same_build"] and doc["builds"][0]["runs"] == [1] and doc["builds"][0]["episodes"] == 2 * EPISODES
    assert doc["builds"][0]["provenance"]["numpy"] == np_v and doc["runs"][0]["workers"] == 1
    page = (tmp_path / "rep" / "index.html").read_text()
    assert 'id="provenance"' in page and "different builds" not in page


def test_a_resumed_run_on_another_machine_gets_its_own_run_row(tmp_path):
    db = tmp_path / "r.db"
    _run(db, episodes=2, max_steps=40)
    other = replace(collect("local", 1), cpu_model="Another CPU 9000", blas="numpy: openblas 0.3.99 Zen pthreads")
    res = _run(db, episodes=4, max_steps=40, provenance=other)  # resumes: seeds 2 and 3 only
    assert res.added == 4  # two arms x two new seeds
    c = sqlite3.connect(db)
    assert c.execute("SELECT id, cpu_model FROM runs ORDER BY id").fetchall()[1] == (2, "Another CPU 9000")
    assert c.execute("SELECT cpu_model FROM runs WHERE id = 1").fetchone()[0] != "Another CPU 9000"
    by_run = dict(c.execute("SELECT run_id, GROUP_CONCAT(DISTINCT seed) FROM episodes GROUP BY run_id").fetchall())
    assert by_run == {1: "0,1", 2: "2,3"}
    code, out = _cli("db", "info", "--db", db)
    assert code == 0 and "2 different builds or machines" in out and "runs 2: " in out and "Another CPU 9000" in out
    code, out = _cli("report", "--db", db, "--out", tmp_path / "rep")
    assert code == 0 and "2 different builds or machines" in out
    doc = json.loads((tmp_path / "rep" / "provenance.json").read_text())
    assert not doc["same_build"] and [b["runs"] for b in doc["builds"]] == [[1], [2]]
    assert [b["episodes"] for b in doc["builds"]] == [4, 4]
    assert 'class="warn">The episodes come from 2 different builds' in (tmp_path / "rep" / "index.html").read_text()


def test_same_runs_are_identical(dbs):
    ag = compare_databases(dbs / "a.db", dbs / "same.db")
    assert ag.identical and len(ag.arms) == 2 and not ag.only
    for r in ag.arms:
        assert (r.common, r.identical, r.verdict, r.max_tightest_diff_m) == (EPISODES, EPISODES, "identical", 0.0)
    code, out = _cli("compare", dbs / "a.db", dbs / "same.db")
    assert code == 0 and "2 matched arms: 2 identical" in out


def test_a_tiny_step_perturbation_is_numerically_different_with_the_same_outcomes(dbs, tmp_path):
    b = tmp_path / "perturbed.db"
    _copy(dbs / "a.db", b)
    c = sqlite3.connect(b)
    c.execute("UPDATE steps SET payload_x_m = payload_x_m + 1e-9 WHERE t = 10 AND episode_id = "
              "(SELECT id FROM episodes WHERE arm_id = 1 AND seed = 3)")
    c.commit()
    c.close()
    # An arm only B has (no episodes), listed apart.
    from twoterm_cli.arms import ArmConfig

    store = open_store(str(b))
    store.arm_id(ArmConfig(workcell="frontier_bench", policy="scripted", predicate="two_site", margin_m=0.05, fallback="hold"))
    store.engine.dispose()
    ag = compare_databases(dbs / "a.db", b)
    first, second = ag.arms
    assert first.verdict == "numerically different, same outcomes" and first.identical == EPISODES - 1
    assert first.columns_differ == ("steps.payload_x_m",) and first.success_b + first.success_c == 0
    assert second.verdict == "identical"
    assert [(x.db, x.label, x.episodes) for x in ag.only] == [("B", "Two-site, 50 mm, hold", 0)]
    code, out = _cli("compare", dbs / "a.db", b, "--format", "json")
    doc = json.loads(out[: out.rindex("}") + 1])
    assert code == 1 and doc["verdicts"]["numerically different, same outcomes"] == 1 and doc["only"][0]["db"] == "B"
    code, out = _cli("compare", dbs / "a.db", b, "--arm", "conjunctive")
    assert code == 0 and "1 matched arm: 1 identical" in out  # the perturbed episode is the unfiltered arm's


def test_a_lower_step_cap_under_the_same_identity_makes_outcomes_differ(dbs):
    ag = compare_databases(dbs / "a.db", dbs / "cap150.db")
    for r in ag.arms:
        # Every seed that succeeded within 300 steps but needed more than 150 fails: discordant one way.
        assert r.verdict == "outcomes differ" and r.success_b >= 8 and r.success_c == 0
        assert r.p_success_holm < 0.05 and r.p_success_holm >= r.p_success
    code, out = _cli("compare", dbs / "a.db", dbs / "cap150.db", "--format", "csv")
    lines = out.splitlines()
    assert code == 1 and lines[-1] == "2 matched arms: 2 outcomes differ"  # the summary, on stderr
    recs = list(csv.DictReader(lines[:-1]))
    assert [r["verdict"] for r in recs] == ["outcomes differ"] * 2 and float(recs[0]["p_success"]) < 0.05


def test_a_few_flipped_outcomes_differ_within_chance(dbs):
    ag = compare_databases(dbs / "a.db", dbs / "cap250.db")
    for r in ag.arms:
        assert 0 < r.success_b + r.success_c < 4 and r.verdict == "outcomes differ within chance"
    assert not ag.identical
    code, out = _cli("compare", dbs / "a.db", dbs / "cap250.db", "--workcell", "frontier_bench", "--allowance", "30")
    assert code == 1 and "hazard allowance 30 mm" in out and "outcomes differ within chance" in out


def test_bad_inputs_are_one_line_with_exit_2(dbs, tmp_path):
    foreign = tmp_path / "foreign.db"
    sqlite3.connect(foreign).execute("CREATE TABLE notes(x)").connection.commit()
    old = tmp_path / "old.db"
    shutil.copy(HERE / "fixtures" / "twoterm_rev0004.db", old)
    other = tmp_path / "other.db"
    shutil.copy(old, other)
    assert _cli("db", "upgrade", "--db", other)[0] == 0  # at head, with only the fixture's arm
    a = dbs / "a.db"
    cases = [
        ((foreign, a), ForeignDatabase, "not a twoterm database"),
        ((a, old), SchemaMismatch, "DB_A is at schema revision 0005, DB_B at 0004"),
        ((a, other), NoCommonArms, "no arm is in both databases"),
        ((a, tmp_path / "missing.db"), StoreError, "no database at"),
    ]
    for (x, y), exc, words in cases:
        with pytest.raises(exc, match=words):
            compare_databases(x, y)
        code, out = _cli("compare", x, y)
        assert code == 2 and out.startswith("error: ") and words in out and len(out.strip().splitlines()) == 1, out
    code, out = _cli("compare", a, a, "--arm", "bogus")
    assert code == 2 and "--arm 'bogus'" in out
    code, out = _cli("compare", a, a, "--workcell", "nowhere")
    assert code == 2 and "after --workcell/--arm" in out


def test_holm():
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([]) == [] and holm([0.5]) == [0.5] and holm([0.9, 0.9]) == [1.0, 1.0]


def test_a_sqlite_file_and_a_postgres_database_compare_alike(tmp_path, pg_url):
    # The same records stored through each backend: identical (booleans read 1/0 from SQLite, True/False from
    # PostgreSQL; steps streamed through a server-side cursor). Then one success flipped on the server.
    from sqlalchemy import text

    from _synthetic import synthetic_record
    from twoterm_cli.arms import ArmConfig

    arms = [ArmConfig(workcell="frontier_bench", policy="scripted"),
            ArmConfig(workcell="frontier_bench", policy="scripted", predicate="conjunctive", margin_m=0.02, fallback="retreat")]
    for db in (str(tmp_path / "s.db"), pg_url):
        store = open_store(db)
        run = store.start_run("x", [])
        for arm in arms:
            i = store.arm_id(arm)
            for seed in range(6):
                rec = synthetic_record(seed, steps=30, modules=2, tightest=0.01 + 0.005 * seed, interventions=2 * arm.filtered)
                rec.activations = {("two_site", 0.02): seed}
                store.record(run, i, rec)
        store.engine.dispose()
    ag = compare_databases(tmp_path / "s.db", pg_url)
    assert ag.identical and [r.identical for r in ag.arms] == [6, 6]
    store = open_store(pg_url)
    with store.engine.begin() as c:
        c.execute(text("UPDATE episodes SET success = FALSE WHERE seed = 2 AND arm_id = 1"))
    store.engine.dispose()
    ag = compare_databases(tmp_path / "s.db", pg_url)
    assert [(r.verdict, r.success_b, r.columns_differ) for r in ag.arms] == [
        ("outcomes differ within chance", 1, ("episodes.success",)), ("identical", 0, ())]
    # --arm by an arm id of DB_A, by a config-hash prefix, by name.
    filtered = arms[1].config_hash[:8]
    for tokens, want in ((("1",), [1]), ((filtered,), [2]), (("conjunctive",), [2]), (("none", "retreat"), [1, 2])):
        assert [r.arm_a for r in compare_databases(tmp_path / "s.db", pg_url, arms=tokens).arms] == want


def test_git_commit_is_the_checkouts_head_dirty_when_tracked_files_changed(tmp_path):
    import subprocess

    from twoterm_cli.store.provenance import git_commit

    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-C", str(repo), "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run(git + ["init", "-q"], check=True)
    (repo / "a.txt").write_text("one\n")
    subprocess.run(git + ["add", "a.txt"], check=True)
    subprocess.run(git + ["commit", "-qm", "x"], check=True)
    subprocess.run(git + ["tag", "v1"], check=True)  # a tag never replaces the commit
    head = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    assert git_commit(repo) == head
    (repo / "results.db").write_text("untracked\n")
    assert git_commit(repo) == head  # an untracked file (a results database) is not a change
    (repo / "a.txt").write_text("two\n")
    assert git_commit(repo) == head + "-dirty"
    plain = tmp_path / "plain"
    plain.mkdir()
    assert git_commit(plain) == "unknown"


def test_a_slim_copy_keeps_every_episode_and_compares_episode_by_episode(dbs, tmp_path):
    slim = tmp_path / "slim.db"
    code, out = _cli("db", "slim", slim, "--db", dbs / "a.db")
    assert code == 0 and "steps and step_clearances left out" in out, out
    full, thin = sqlite3.connect(dbs / "a.db"), sqlite3.connect(slim)
    for table in ("runs", "arms", "episodes", "predicate_activations"):
        # Every row, ids included: arm and run ids in the slim file are the original's.
        assert full.execute(f"SELECT * FROM {table} ORDER BY 1, 2, 3").fetchall() == \
            thin.execute(f"SELECT * FROM {table} ORDER BY 1, 2, 3").fetchall(), table
    assert thin.execute("SELECT COUNT(*) FROM steps").fetchone() == (0,)
    assert thin.execute("PRAGMA journal_mode").fetchone() == ("delete",)  # one self-contained file
    whole = tmp_path / "whole.db"
    _copy(dbs / "a.db", whole)  # the WAL included
    assert slim.stat().st_size < whole.stat().st_size / 3
    full.close()
    thin.close()
    ag = compare_databases(dbs / "a.db", slim)
    assert ag.identical and ag.not_compared == ("steps (none stored in B)", "step_clearances (none stored in B)")
    code, out = _cli("compare", slim, dbs / "a.db")
    assert code == 0 and "not compared: steps (none stored in A)" in out
    # An episode-level difference is still seen against the slim copy: outcomes are what it keeps.
    ag = compare_databases(slim, dbs / "cap150.db")
    assert all(r.verdict == "outcomes differ" for r in ag.arms)
    # Bad input: an existing target is never overwritten; an outdated source is named.
    code, out = _cli("db", "slim", slim, "--db", dbs / "a.db")
    assert code == 2 and out.startswith("error: ") and "exists" in out and len(out.strip().splitlines()) == 1
    old = tmp_path / "old.db"
    shutil.copy(HERE / "fixtures" / "twoterm_rev0004.db", old)
    code, out = _cli("db", "slim", tmp_path / "x.db", "--db", old)
    assert code == 2 and "twoterm db upgrade" in out and not (tmp_path / "x.db").exists()
