"""Counterfactual prefix sharing gives exactly the episodes of running every arm from scratch."""

import numpy as np
import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.rollout.episodes import run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.running.build import make_filter, make_noise
from twoterm_cli.rollout.sharing import ArmRun, run_shared
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load

ARMS = {
    "none": ArmConfig("frontier_bench", "scripted"),
    "hold": ArmConfig("frontier_bench", "scripted", "conjunctive", 0.03, None, "hold"),
    "retreat": ArmConfig("frontier_bench", "scripted", "two_site", 0.02, None, "retreat"),
    "search": ArmConfig("frontier_bench", "scripted", "two_site", 0.01, None, "sampled_search"),
    "barrier": ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.005, "barrier_projection"),
    "composite": ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.01, "retreat"),
    "noise": ArmConfig("frontier_bench", "scripted", "two_site", 0.01, None, "retreat", noise_kind="terminal", noise_sigma_m=0.01),
    "never": ArmConfig("frontier_bench", "scripted", "conjunctive", 0.001, None, "retreat"),
}
FIELDS = ("payload_pos", "true_clearance", "seen_clearance", "rejected", "fallback", "slack", "contact", "cmd", "exec",
          "held", "no_direction")


def _same(a, b, where):
    assert a.status == b.status and a.success == b.success and a.steps == b.steps, where
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if x is None or y is None:
            assert x is None and y is None, (where, f)
            continue
        if x.dtype == object:
            assert list(x) == list(y), (where, f)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"{where} {f}")
    assert (a.forecast_err_median_m, a.forecast_err_p90_m) == (b.forecast_err_median_m, b.forecast_err_p90_m), where


@pytest.mark.slow
def test_shared_equals_from_scratch(monkeypatch):
    """Both ways of branching (restore in process, fork) give every arm exactly its from-scratch episode."""
    from twoterm_cli.rollout import sharing

    wc = Workcell(load("frontier_bench"), backend="lean")  # the default stepping path
    pol = make_policy("scripted")
    try:
        alone = {(seed, k): run_episode(wc, pol, seed, make_filter(a), make_noise(a), max_steps=220).record
                 for seed in (0, 1) for k, a in ARMS.items()}
        assert sharing.branch_mode(wc, pol) == "restore"  # the lean backend's default
        for mode in ("restore", "fork"):
            monkeypatch.setattr(sharing, "branch_mode", lambda w, p, mode=mode: mode)
            branched = inherited_all = 0
            for seed in (0, 1):
                runs = [ArmRun(k, make_filter(a), make_noise(a)) for k, a in ARMS.items()]
                shared = run_shared(wc, pol, seed, runs, max_steps=220)
                for k, a in ARMS.items():
                    got = shared[k].record
                    _same(got, alone[seed, k], (mode, seed, k))
                    if a.filtered:
                        # It rides the trunk until its first rejection, so it cannot lead a group before it.
                        first = int(got.rejected.argmax()) if got.rejected.any() else got.steps
                        assert first <= got.inherited_steps, (mode, seed, k)
                        if got.inherited_steps == got.steps:
                            inherited_all += 1
                        else:
                            branched += 1
                    else:
                        assert got.inherited_steps == 0
            assert branched >= 4 and inherited_all >= 2, mode  # both paths were exercised
    finally:
        wc.close()


@pytest.mark.slow
def test_arms_that_execute_the_same_actions_ride_one_branch(monkeypatch):
    """Conjunctive 20 mm and composite 20/5 mm first reject at one step and retreat alike until the floor binds:
    one branch carries both (each with its own decisions), then splits; every record is its from-scratch episode."""
    from twoterm_cli.rollout import sharing

    arms = {"none": ARMS["none"],
            "conj": ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat"),
            "floor": ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.005, "retreat")}
    wc = Workcell(load("frontier_bench"), backend="lean")
    pol = make_policy("scripted")
    try:
        alone = {k: run_episode(wc, pol, 7, make_filter(a), make_noise(a), max_steps=220).record for k, a in arms.items()}
        for mode in ("restore", "fork"):
            monkeypatch.setattr(sharing, "branch_mode", lambda w, p, mode=mode: mode)
            runs = [ArmRun(k, make_filter(a), make_noise(a)) for k, a in arms.items()]
            got = {k: r.record for k, r in run_shared(wc, pol, 7, runs, max_steps=220).items()}
            for k in arms:
                _same(got[k], alone[k], (mode, k))
            conj, floor = got["conj"], got["floor"]
            first = int(floor.rejected.argmax())
            assert conj.rejected[first] and conj.inherited_steps == first  # the branch's leader
            # The rider rejected with it, for several steps, before their actions parted.
            assert first < floor.inherited_steps < floor.steps and floor.rejected[first:floor.inherited_steps].sum() >= 3
            np.testing.assert_array_equal(conj.exec[:floor.inherited_steps], floor.exec[:floor.inherited_steps])
            assert not np.array_equal(conj.exec[floor.inherited_steps], floor.exec[floor.inherited_steps])
    finally:
        wc.close()


@pytest.mark.slow
def test_branches_restored_in_process_do_not_depend_on_their_order():
    """Forward vs reverse branch order: four fallbacks first reject at the same step and branch one after another
    from one restored state; each gets the same episode in either order, and the trunk goes on unchanged."""
    fallbacks = ("hold", "retreat", "sampled_search", "barrier_projection")
    arms = {"none": ARMS["none"]} | {
        f: ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.005, f) for f in fallbacks}
    wc = Workcell(load("frontier_bench"), backend="lean")
    pol = make_policy("scripted")
    try:
        for seed in (0, 7):  # seeds where the composite arms reject within the step cap
            out = []
            for keys in (list(arms), list(arms)[::-1]):
                runs = [ArmRun(k, make_filter(arms[k]), make_noise(arms[k])) for k in keys]
                out.append({k: r.record for k, r in run_shared(wc, pol, seed, runs, max_steps=200).items()})
            forward, reverse = out
            starts = {forward[f].inherited_steps for f in fallbacks}
            assert len(starts) == 1 and forward[fallbacks[0]].inherited_steps < forward[fallbacks[0]].steps, starts
            assert len({forward[f].exec.tobytes() for f in fallbacks}) == len(fallbacks)  # they did diverge
            for k in arms:
                _same(forward[k], reverse[k], (seed, k))
    finally:
        wc.close()


def test_restoring_puts_back_every_field_and_repeats_exactly():
    """Exact repeat: steps run inside ``restoring`` leave no trace, and running them again gives the same numbers."""
    import mujoco

    from twoterm_cli.seeds import LAYOUT_STREAM, episode_rng

    wc = Workcell(load("frontier_bench"), backend="lean")
    pol = make_policy("scripted")
    try:
        obs = wc.reset(5, episode_rng(5, LAYOUT_STREAM))
        pol.reset(5, wc.spec.instruction)
        for _ in range(40):
            obs = wc.step(pol.act(obs))
        m, d = wc.sim.model._model, wc.sim.data._data

        def snapshot():
            full = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
            mujoco.mj_getState(m, d, full, mujoco.mjtState.mjSTATE_INTEGRATION)
            derived = [np.array(getattr(d, f)) for f in ("site_xpos", "xquat", "geom_xpos", "qfrc_bias", "qacc")]
            return (full, derived, d.ncon, np.array(d.contact.geom[:d.ncon]), wc.lean.get_state()["gripper_action"],
                    wc.t, wc.env.timestep, wc.geometry.terminal_clearances(np.zeros((1, 3))))

        def roll(o, n=30):
            trail = []
            for _ in range(n):
                o = wc.step(np.r_[0.6, -0.4, 0.3, 0, 0, 0, 1.0])
                trail.append(np.r_[d.qpos, d.qvel, d.ctrl])
            return np.array(trail)

        before = snapshot()
        with wc.restoring():
            first = roll(obs)
        after = snapshot()
        with wc.restoring():
            second = roll(obs)
        np.testing.assert_array_equal(first, second)
        assert not np.array_equal(first[0], first[-1])  # the roll moved the arm
        for x, y in zip(before, after):
            if isinstance(x, list):
                for u, v in zip(x, y):
                    np.testing.assert_array_equal(u, v)
            else:
                np.testing.assert_array_equal(x, y)
        with wc.restoring():  # levels nest: a branch of a branch
            roll(obs, 5)
            middle = snapshot()
            with wc.restoring():
                roll(obs, 7)
            for x, y in zip(middle, snapshot()):
                for u, v in zip(x, y) if isinstance(x, list) else ((x, y),):
                    np.testing.assert_array_equal(u, v)
        for x, y in zip(before, snapshot()):
            for u, v in zip(x, y) if isinstance(x, list) else ((x, y),):
                np.testing.assert_array_equal(u, v)
    finally:
        wc.close()
    slow = Workcell(load("frontier_bench"))  # robosuite's own stepping: its controllers are not captured
    try:
        slow.reset(0, episode_rng(0, LAYOUT_STREAM))
        assert not slow.can_restore
        with pytest.raises(RuntimeError, match="fork"):
            with slow.restoring():
                pass
    finally:
        slow.close()


def test_shared_and_no_share_commands_store_the_same_rows(tmp_path):
    """End to end: the fallback and noise commands give identical rows with and without --no-share."""
    import sqlite3

    from typer.testing import CliRunner

    from twoterm_cli._resources import workcells_dir
    from twoterm_cli.cli import app

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    wc = tmp_path / "short.toml"
    wc.write_text(text.replace('name = "frontier_bench"', 'name = "short"').replace("max_steps = 300", "max_steps = 170"))
    commands = [
        ["fallback", "-p", "composite", "--margin", "20", "--floor", "5", "--fallbacks", "hold,retreat,sampled_search,barrier_projection"],
        ["noise", "-p", "two_site", "--margin", "10", "--terminal-sigma", "10", "--payload-sigma", "10"],
    ]

    def rows(db):
        c = sqlite3.connect(db)
        out = {}
        for h, seed, eid, succ, steps, interv in c.execute(
                "SELECT a.config_hash, e.seed, e.id, e.success, e.steps, e.interventions FROM episodes e JOIN arms a ON a.id = e.arm_id"):
            st = c.execute("SELECT t, payload_x_m, payload_y_m, payload_z_m, rejected, fallback, slack_m, contact, exec_dx, exec_dy,"
                           " exec_dz, fallback_held, no_direction FROM steps WHERE episode_id = ? ORDER BY t", (eid,)).fetchall()
            cl = c.execute("SELECT t, module, terminal, true_m, seen_m FROM step_clearances WHERE episode_id = ? ORDER BY t, module, terminal",
                           (eid,)).fetchall()
            out[(h, seed)] = (succ, steps, interv, st, cl)
        inherited = c.execute("SELECT SUM(inherited_steps) FROM episodes").fetchone()[0]
        return out, inherited

    got = {}
    for share in (True, False):
        db = tmp_path / f"{share}.db"
        for cmd in commands:
            args = [*cmd, "-n", "2", "-j", "1", "-w", str(wc), "--db", str(db), "-q"] + ([] if share else ["--no-share"])
            r = CliRunner().invoke(app, args)
            assert r.exit_code == 0, r.output
        got[share] = rows(db)
    assert got[True][0] == got[False][0]
    assert got[True][1] > 0 and got[False][1] == 0  # sharing inherited steps; from scratch inherited none


def test_a_refused_fork_falls_back_to_the_same_records_from_scratch(monkeypatch):
    """The kernel refusing a branch process (ENOMEM once killed a whole study) costs time, never records."""
    import errno
    import os

    from twoterm_cli.rollout import sharing
    from twoterm_cli.running.executor import SeedTask, WorkerState

    from dataclasses import replace

    arms = tuple(replace(ARMS[k], max_steps=220, backend="lean") for k in ("none", "hold"))
    state = WorkerState()
    want = {a.config_hash: r.record for a, r in state.run(SeedTask(0, arms, share=False))}
    tries = []

    def refuse():
        tries.append(1)
        raise OSError(errno.ENOMEM, "Cannot allocate memory")

    monkeypatch.setattr(sharing.os, "fork", refuse)
    monkeypatch.setattr(sharing, "FORK_PAUSE_S", 0.0)
    monkeypatch.setattr(sharing, "branch_mode", lambda w, p: "fork")  # the lean backend restores in process by default
    got = {a.config_hash: r for a, r in state.run(SeedTask(0, arms, share=True))}
    assert len(tries) == sharing.FORK_TRIES  # retried, then gave up sharing for this seed
    assert got[arms[1].config_hash].record.rejected.any()  # the filtered arm did need a branch
    for h, rec in want.items():
        _same(got[h].record, rec, h)
        assert got[h].record.inherited_steps == 0
    assert os.fork is refuse


def test_a_worker_keeps_few_simulators_and_a_rebuilt_one_gives_the_same_episodes(monkeypatch):
    # A worker that kept every workcell it met would reserve more address
    # space than the kernel lets a process fork with, and stop branching.
    from dataclasses import replace

    from twoterm_cli.running.executor import SeedTask, WorkerState

    closed = []
    real_close = Workcell.close
    monkeypatch.setattr(Workcell, "close", lambda self: (closed.append(self.spec.name), real_close(self)))
    a = tuple(replace(ARMS[k], max_steps=120, backend="lean") for k in ("none", "hold"))
    b = (ArmConfig("narrow_pair", "scripted", max_steps=120, backend="lean"),)
    state = WorkerState(max_workcells=1)
    first = {x.config_hash: r.record for x, r in state.run(SeedTask(3, a))}
    state.run(SeedTask(3, b))
    assert closed == ["frontier_bench"] and len(state.workcells) == 1
    again = {x.config_hash: r.record for x, r in state.run(SeedTask(3, a))}  # rebuilt from its spec
    assert closed == ["frontier_bench", "narrow_pair"]
    for h, rec in first.items():
        _same(again[h], rec, h)
    with pytest.raises(ValueError, match="max_workcells"):
        WorkerState(max_workcells=0)
