"""The Ray executor on a local Ray with 2 CPUs: the same rows as the local pool, also when an actor is killed
mid-run (its episode re-run elsewhere), MUJOCO_GL through runtime_env, and a clear exit 2 without the extra.

Real actors and real physics (tiny episodes: a 15-step cap). Ray's start costs
seconds, so one session serves the module; the executor uses a session it
finds as it is.
"""

import hashlib
import sys
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.store.engine import database_url

ray = pytest.importorskip("ray", reason="the ray extra is not installed: pip install '.[ray]'")

from twoterm_cli.running.ray_executor import RayExecutor, actor_env  # noqa: E402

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


def test_ray_into_postgresql_stores_the_rows_local_stores_into_sqlite_even_when_an_actor_dies(
        ray_session, short_workcell, tmp_path, pg_url, monkeypatch):
    # Kill the busiest of the two actors as soon as the first seed is in: what it
    # held (one seed mid-episode, maybe one queued) runs again on a fresh actor.
    seen = {}
    real_run = RayExecutor.run

    def run_killing_one(self, tasks):
        for item in real_run(self, tasks):
            if "killed" not in seen:
                busiest = max(self.load, key=self.load.get)
                seen["killed"] = self.load[busiest]
                ray.kill(busiest, no_restart=True)
            yield item
        seen["reruns"] = self.reruns

    monkeypatch.setattr(RayExecutor, "run", run_killing_one)
    args = ["frontier", "--predicate", "two-site", "--margins", "15", "--episodes", 4, "--max-steps", STEPS,
            "--workcell", short_workcell, "--quiet", "--workers", 2]
    run = lambda *a: CliRunner().invoke(app, [str(x) for x in (*args, *a)])  # noqa: E731
    r = run("--db", tmp_path / "local.db")
    assert r.exit_code == 0, r.output
    r = run("--executor", "ray", "--db", pg_url)
    assert r.exit_code == 0, r.output
    assert "8 episodes added" in r.output
    assert seen["killed"] >= 1 and seen["reruns"] >= 1
    local, remote = _rows(tmp_path / "local.db"), _rows(pg_url)
    assert local == remote and len(local) == 8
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
