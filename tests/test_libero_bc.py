"""`--policy bc` on a LIBERO workcell: the shipped clone of its LIBERO task, run for real on LIBERO's scene.

Real LIBERO scene (rpent-libero on robosuite 1.5.2 with the libero-pro
assets), lean backend, a small step budget.
"""

import json
from pathlib import Path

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
def test_the_libero_clone_runs_an_episode_on_libero_s_scene(tmp_path):
    """A short real episode from the CLI: the arm is the LIBERO checkpoint, and the clone reaches for the bottle."""
    db = tmp_path / "bc.db"
    steps = 100
    r = CliRunner().invoke(app, ["reach", "-w", "libero_frontier_bench", "--policy", "bc", "-n", "1", "--max-steps",
                                 str(steps), "-j", "1", "--backend", "lean", "--db", str(db), "-q"])
    assert r.exit_code == 0, r.output

    def sql(q):
        out = CliRunner().invoke(app, ["sql", "--db", str(db), "--format", "json", q])
        assert out.exit_code == 0, out.output
        return json.loads(out.output)

    arm = sql("SELECT policy, policy_digest FROM arms")[0]
    assert arm["policy"] == "bc" and arm["policy_digest"] == load_checkpoint(CKPT / FILE).digest
    row = sql("SELECT count(*) AS n, max(abs(cmd_dx) + abs(cmd_dy) + abs(cmd_dz)) AS u, "
              "max(payload_z_m) - min(payload_z_m) AS lift FROM steps")[0]
    assert row["n"] == steps and row["u"] > 0.1
    assert row["lift"] > LIFT_M, row  # it grasped the bottle and lifted it off the floor within the budget
