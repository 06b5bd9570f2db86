"""`--policy bc` on a LIBERO workcell: the shipped clone of its LIBERO task, run for real on LIBERO's scene.

Real LIBERO scene (rpent-libero on robosuite 1.5.2 with the libero-pro
assets), lean backend, a small step budget.
"""

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.policies.base import PolicyError
from twoterm_cli.policies.bc import load_checkpoint
from twoterm_cli.policies.bc_tasks import SHIPPED, checkpoint_file, is_libero_row, task_of
from twoterm_cli.policies.registry import make_policy_check, policy_digest, resolve
from twoterm_cli.workcells.spec import builtin_names, load

CKPT = Path(__file__).resolve().parents[1] / "twoterm_cli" / "policies" / "checkpoints"
FILE = "bc_libero_frontier_bench.npz"
#: The LIBERO workcells on libero_object task 3 (the bbq sauce from its init-state-0 spot to the basket):
#: they differ only in their modules, so they share one task and its clone.
TASK3 = ("libero_frontier_bench", "libero_narrow_pair", "libero_multi_module", "libero_held_out_layout",
         "libero_fixed_bench_38", "libero_fixed_bench_72_raised")


def test_the_libero_rows_are_the_libero_workcells():
    # is_libero_row keeps home-built resolution from reading LIBERO's files: it must agree with the specs.
    for name in builtin_names():
        assert is_libero_row(name) == (load(name).libero is not None), name
    assert ("libero_frontier_bench", FILE) in SHIPPED


@pytest.mark.parametrize("workcell", TASK3)
def test_plain_bc_resolves_to_the_libero_task_s_checkpoint(workcell):
    entry, path = resolve("bc", load(workcell))
    assert entry.name == "bc" and Path(path).name == FILE and Path(path).is_file()


def test_the_libero_clone_is_its_own_arm_and_was_trained_there():
    c = load_checkpoint(CKPT / FILE)
    spec = load("libero_frontier_bench")
    assert c.meta["workcell"] == "libero_frontier_bench" and c.meta["workcell_digest"] == spec.digest
    assert "demo_policy" not in c.meta  # the workcell's own policy, scripted
    assert c.meta["train"]["demos"] == 200 and c.meta["train"]["epochs"] == 60 and c.meta["train"]["seed"] == 0
    # Not the home-built carton's clone, though both tasks are `scripted`: another payload, pick and place.
    assert task_of(spec) != task_of(load("frontier_bench"))
    assert policy_digest("bc", spec) == c.digest != policy_digest("bc", load("frontier_bench"))


def test_the_libero_second_policy_has_its_own_arc_clone():
    # The bowl task of LIBERO-Spatial, cloned from scripted_arc demos as the home-built second policy is.
    spec = load("libero_second_policy")
    path = resolve("bc", spec)[1]
    c = load_checkpoint(path)
    assert Path(path).name == "bc_libero_bowl_arc.npz" and c.meta["demo_policy"] == "scripted_arc"
    assert c.meta["workcell"] == "libero_second_policy" and c.meta["train"]["demos"] == 200
    assert c.digest not in {policy_digest("bc", load(w)) for w in ("libero_frontier_bench", "second_policy")}


def test_an_explicit_path_wins_on_a_libero_workcell(tmp_path):
    p = tmp_path / "mine.npz"
    p.write_bytes((CKPT / "bc_frontier_bench.npz").read_bytes())
    spec = load("libero_frontier_bench")
    assert resolve(f"bc:{p}", spec)[1] == str(p)
    assert policy_digest(f"bc:{p}", spec) == load_checkpoint(CKPT / "bc_frontier_bench.npz").digest


def test_a_libero_task_without_a_checkpoint_is_one_line_before_any_episode(tmp_path):
    with pytest.raises(PolicyError, match=r"no shipped BC checkpoint for workcell 'libero_carried_milk' \(task: milk_1 by"):
        make_policy_check("bc", {}, load("libero_carried_milk"))
    with pytest.raises(PolicyError):
        checkpoint_file(load("libero_carried_milk"))
    db = tmp_path / "t.db"
    r = CliRunner().invoke(app, ["reach", "-w", "libero_carried_milk", "--policy", "bc", "-n", "1", "--db", str(db), "-q"])
    assert r.exit_code == 2
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "'libero_carried_milk'" in lines[0] and "milk_1" in lines[0]


@pytest.mark.slow
def test_the_libero_clone_runs_an_episode_on_libero_s_scene():
    """A short real episode (lean backend, 80 steps): the clone brings its open fingers down around the bottle.

    That is as far as it gets: over seeds 0-191 it never closes the gripper
    (docs/workcells.md, "Calibration of the LIBERO workcells"). The demos stall
    with the fingers at the floor and close after a pause the observation does
    not show, so on those states the chunk votes open. Asserted here is the
    reach, which a clone that ignored the payload, a wrong frame or a wrong
    checkpoint would not do.
    """
    from twoterm_cli.rollout.episodes import start_episode
    from twoterm_cli.policies.bc import BCPolicy, features
    from twoterm_cli.policies.registry import make_policy
    from twoterm_cli.workcells.env import Workcell

    spec = load("libero_frontier_bench")
    pol = make_policy("bc", spec)
    assert isinstance(pol, BCPolicy) and pol.ckpt.digest == load_checkpoint(CKPT / FILE).digest
    wc = Workcell(spec, backend="lean")
    try:
        start = start_episode(wc, pol, 0, None, None)
        obs, moved = start.obs, 0.0
        f0 = features(obs)
        for _ in range(80):
            a = pol.act(obs)
            moved = max(moved, float(np.abs(a[:3]).sum()))
            obs = wc.step(a)
        f = features(obs)
    finally:
        wc.close()
    eef, payload = f[0:3], f[9:12]  # heights above the floor (FEATURES)
    assert moved > 0.1
    assert np.linalg.norm(f0[0:2] - f0[9:11]) > 0.15  # it started 200 mm away
    assert np.linalg.norm(eef[:2] - payload[:2]) < 0.02  # now over the bottle's centre, within 20 mm
    assert eef[2] < payload[2] + 0.03  # and down around it (its top is about 55 mm above its centre)
