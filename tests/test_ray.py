"""The Ray executor on a local Ray with 2 CPUs: the same records and rows as the local pool, a killed actor's
episode re-run elsewhere, MUJOCO_GL through runtime_env, and a clear exit 2 without the extra.

Real actors and real physics (tiny episodes: a 15-step cap). Ray's start costs
seconds, so one session serves the module; the executor uses a session it
finds as it is.
"""

import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import create_engine, text
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.executor import LocalExecutor
from twoterm_cli.experiments import Settings
from twoterm_cli.experiments.commands import frontier
from twoterm_cli.experiments.common import plan_tasks
from twoterm_cli.store.engine import database_url

ray = pytest.importorskip("ray", reason="the ray extra is not installed: pip install '.[ray]'")

from twoterm_cli.ray_executor import RayExecutor, actor_env  # noqa: E402

STEPS = 15


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def short_workcell(tmp_path_factory):
    from twoterm_cli._resources import workcells_dir

    text_ = (workcells_dir() / "frontier_bench.toml").read_text()
    p = tmp_path_factory.mktemp("wc") / "short_bench.toml"
    p.write_text(text_.replace('name = "frontier_bench"', 'name = "short_bench"'))
    return str(p)


def _records(executor, tasks):
    return {(arm.config_hash, task.seed): res.record for task, arm, res in executor.run(tasks)}


def _same(a, b) -> None:
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        for name, v in vars(x).items():
            w = getattr(y, name)
            if name == "wall_s":
                continue
            if isinstance(v, np.ndarray) and v.dtype.kind == "f":
                assert np.array_equal(v, w, equal_nan=True), (k, name)
            elif isinstance(v, np.ndarray):
                assert v.shape == w.shape and v.tolist() == w.tolist(), (k, name)
            else:
                assert v == w, (k, name)


def test_same_records_as_local_and_a_killed_actor_loses_only_its_episode(ray_session, short_workcell):
    # (An undisturbed Ray run giving the local rows is the CLI test below.)
    s = Settings(workcells=(short_workcell,), episodes=4, workers=2, max_steps=STEPS)
    plan = frontier(s, "conjunctive", [0.010, 0.030])
    tasks = plan_tasks(plan.arms, {}, s)
    local = _records(LocalExecutor(1), tasks)
    assert len(local) == 12 and all(r.status == "ok" for r in local.values())

    # Kill the busiest actor as soon as the first seed is in: what it held runs again on a fresh actor.
    ex = RayExecutor(2)
    got, killed = {}, None
    for task, arm, res in ex.run(tasks):
        got[(arm.config_hash, task.seed)] = res.record
        if killed is None:
            killed = max(ex.load, key=ex.load.get)
            assert ex.load[killed] >= 1
            ray.kill(killed, no_restart=True)
    assert ex.reruns >= 1
    _same(got, local)


def test_actors_get_mujoco_gl_through_runtime_env(ray_session, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    assert actor_env()["MUJOCO_GL"] == "egl"
    monkeypatch.delenv("MUJOCO_GL")
    assert actor_env()["MUJOCO_GL"] == "egl"  # the headless default, as local workers use
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    actor = RayExecutor(1)._new_actor()
    try:
        assert ray.get(actor.getenv.remote("MUJOCO_GL")) == "osmesa"
    finally:
        ray.kill(actor)


def _plain(row) -> tuple:
    # SQLite gives booleans as 0/1, PostgreSQL as False/True.
    return tuple(int(v) if isinstance(v, bool) else v for v in row)


def _rows(db):
    """Episode and step content keyed by (arm config hash, seed), on any backend, independent of ids and order."""
    engine = create_engine(database_url(db))
    eps = {}
    with engine.connect() as c:
        for h, seed, status, succ, steps, interv, tight, eid in c.execute(text(
                "SELECT a.config_hash, e.seed, e.status, e.success, e.steps, e.interventions, e.tightest_clearance_m, e.id"
                " FROM episodes e JOIN arms a ON a.id = e.arm_id")):
            dig = hashlib.sha256()
            for row in c.execute(text("SELECT t, payload_x_m, payload_y_m, payload_z_m, rejected, fallback, slack_m, cmd_dx, exec_dx"
                                      " FROM steps WHERE episode_id = :e ORDER BY t"), {"e": eid}):
                dig.update(repr(_plain(row)).encode())
            for row in c.execute(text("SELECT t, module, terminal, true_m, seen_m FROM step_clearances WHERE episode_id = :e"
                                      " ORDER BY t, module, terminal"), {"e": eid}):
                dig.update(repr(_plain(row)).encode())
            eps[(h, seed)] = (status, bool(succ), steps, interv, tight, dig.hexdigest())
    engine.dispose()
    return eps


def test_cli_ray_into_postgresql_stores_the_rows_local_stores_into_sqlite(ray_session, short_workcell, tmp_path, pg_url):
    args = ["frontier", "--predicate", "two-site", "--margins", "15", "--episodes", 3, "--max-steps", STEPS,
            "--workcell", short_workcell, "--quiet", "--workers", 2]
    run = lambda *a: CliRunner().invoke(app, [str(x) for x in (*args, *a)])  # noqa: E731
    r = run("--db", tmp_path / "local.db")
    assert r.exit_code == 0, r.output
    r = run("--executor", "ray", "--db", pg_url)
    assert r.exit_code == 0, r.output
    assert "6 episodes added" in r.output
    local, remote = _rows(tmp_path / "local.db"), _rows(pg_url)
    assert local == remote and len(local) == 6
    # Resume: the same command again finds every (arm, seed) stored and runs nothing.
    r = run("--executor", "ray", "--db", pg_url)
    assert r.exit_code == 0 and "0 episodes added" in r.output, r.output


def test_without_the_extra_exit_2_names_the_pip_command(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError, as where it is not installed
    db = tmp_path / "none.db"
    r = CliRunner().invoke(app, ["frontier", "--margins", "10", "--episodes", 1, "--executor", "ray", "--db", str(db)])
    assert r.exit_code == 2 and "pip install 'twoterm[ray]'" in r.output and "Traceback" not in r.output
    assert not Path(db).exists()
    r = CliRunner().invoke(app, ["frontier", "--margins", "10", "--episodes", 1, "--executor", "dask", "--db", str(db)])
    assert r.exit_code == 2 and "--executor" in r.output
    r = CliRunner().invoke(app, ["frontier", "--margins", "10", "--episodes", 1, "--ray-address", "auto", "--db", str(db)])
    assert r.exit_code == 2 and "--ray-address is for --executor ray" in r.output
