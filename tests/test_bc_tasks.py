"""`--policy bc` means the shipped checkpoint of the workcell's task; bc:PATH wins; a task without one is an error."""

import json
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

CKPT_DIR = Path(__file__).resolve().parents[1] / "twoterm_cli" / "policies" / "checkpoints"


def test_every_shipped_checkpoint_was_trained_on_its_row_and_is_valid():
    files = sorted(f for _, f in SHIPPED)
    assert files == sorted(p.name for p in CKPT_DIR.glob("*.npz"))  # no file shipped without a row, no row without a file
    tasks = set()
    for workcell, name in SHIPPED:
        c = load_checkpoint(CKPT_DIR / name)  # checks the content hash, format, features and shapes
        spec = load(workcell)
        assert c.meta["workcell"] == workcell
        assert c.meta.get("demo_policy", "scripted") == spec.policy  # the demos came from the workcell's own policy
        assert c.meta["workcell_digest"] == spec.digest  # trained on the workcell as it is today
        tasks.add(task_of(spec))
    assert len(tasks) == len(SHIPPED)  # one checkpoint per task: the table is not ambiguous


def test_the_arc_policy_has_its_own_checkpoint():
    carton = resolve("bc", load("frontier_bench"))[1]
    arc = resolve("bc", load("second_policy"))[1]
    assert Path(arc).name == "bc_bowl_arc.npz" and Path(carton).name == "bc_frontier_bench.npz"
    assert load_checkpoint(arc).meta["demo_policy"] == "scripted_arc"
    assert policy_digest("bc", load("second_policy")) != policy_digest("bc", load("frontier_bench"))


@pytest.mark.parametrize("workcell,expected", [
    ("frontier_bench", "bc_frontier_bench.npz"), ("fixed_bench_38_raised", "bc_frontier_bench.npz"),
    ("multi_module", "bc_frontier_bench.npz"), ("held_out_layout", "bc_frontier_bench.npz"),
    ("reach_can_72_119", "bc_can.npz"), ("reach_can_72_196", "bc_can.npz"), ("reach_bar_50_196", "bc_bar.npz"),
    ("reach_bowl_50_196_beside", "bc_bowl_arc.npz"), ("carried_cereal", "bc_cereal.npz"),
])
def test_plain_bc_resolves_by_task_not_by_module(workcell, expected):
    entry, path = resolve("bc", load(workcell))
    assert entry.name == "bc" and Path(path).name == expected and Path(path).is_file()


def test_every_builtin_workcell_has_a_checkpoint():
    # The home-built workcells (the paper protocol's): each task has a shipped clone.
    for name in builtin_names():
        if not name.startswith("libero_"):
            assert checkpoint_file(load(name)).endswith(".npz")


def test_a_libero_workcell_without_a_checkpoint_says_so():
    # The milk's LIBERO task has no clone: --policy bc there is one line naming the workcell and how to train one.
    with pytest.raises(PolicyError, match=r"no shipped BC checkpoint for workcell 'libero_carried_milk'.*twoterm policy train"):
        checkpoint_file(load("libero_carried_milk"))


def test_an_explicit_path_wins(tmp_path):
    p = tmp_path / "mine.npz"
    p.write_bytes((CKPT_DIR / "bc_can.npz").read_bytes())
    assert resolve(f"bc:{p}", load("frontier_bench"))[1] == str(p)
    assert policy_digest(f"bc:{p}", load("frontier_bench")) == policy_digest("bc", load("reach_can_72_196"))


def _edited(tmp_path, old: str, new: str, name: str = "other_task") -> Path:
    text = (Path(__file__).resolve().parents[1] / "workcells" / "frontier_bench.toml").read_text()
    assert old in text
    p = tmp_path / f"{name}.toml"
    p.write_text(text.replace(old, new).replace('name = "frontier_bench"', f'name = "{name}"'))
    return p


@pytest.mark.parametrize("old,new,what", [('payload = "carton"', 'payload = "milk"', "milk by scripted"),
                                          ("pick_mm = [-20, -200]", "pick_mm = [60, -200]", "from (60, -200) mm")])
def test_a_task_without_a_checkpoint_is_one_error_naming_workcell_and_task(tmp_path, old, new, what):
    spec = load(str(_edited(tmp_path, old, new)))
    with pytest.raises(PolicyError) as e:
        make_policy_check("bc", {}, spec)
    msg = str(e.value)
    assert "'other_task'" in msg and what in msg and "bc:" in msg
    make_policy_check(f"bc:{CKPT_DIR / 'bc_frontier_bench.npz'}", {}, spec)  # an explicit checkpoint still runs there


def test_cli_refuses_the_arm_before_any_episode(tmp_path):
    wc = _edited(tmp_path, 'payload = "carton"', 'payload = "milk"')
    db = tmp_path / "t.db"
    r = CliRunner().invoke(app, ["reach", "-w", str(wc), "--policy", "bc", "-n", "1", "--db", str(db), "-q"])
    assert r.exit_code == 2
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "no shipped BC checkpoint for workcell 'other_task'" in lines[0] and "milk" in lines[0]


def test_arms_carry_the_digest_of_their_own_task():
    from twoterm_cli.running.experiments import Settings
    from twoterm_cli.running.experiments.commands import reach

    s = Settings(workcells=("frontier_bench", "reach_can_72_196", "second_policy"), policy="bc", episodes=1)
    arms = {a.workcell: a for a in reach(s).arms}
    digests = {w: a.policy_digest for w, a in arms.items()}
    assert len(set(digests.values())) == 3 and all(a.policy == "bc" for a in arms.values())
    assert digests["reach_can_72_196"] == load_checkpoint(CKPT_DIR / "bc_can.npz").digest


def test_the_paper_protocol_on_bc_resolves_every_experiments_checkpoint():
    from twoterm_cli.running.experiments import Settings, load_protocol, plan_study
    from twoterm_cli.policies.bc_tasks import checkpoint_for

    study = plan_study(load_protocol("paper"), Settings(workcells=("frontier_bench",), policy="bc", workers=1), episodes=2)
    assert {e.name for e, _ in study.plans} == {e.name for e in load_protocol("paper").experiments}
    for a in study.arms:
        assert a.policy == "bc"
        assert a.policy_digest == load_checkpoint(checkpoint_for(load(a.workcell))).digest, a.workcell
    used = {Path(checkpoint_for(load(a.workcell))).name for a in study.arms}
    # The paper's protocol uses every shipped home-built task, the arc bowl included (LIBERO's: tests/test_libero_bc.py).
    assert used == {f for w, f in SHIPPED if not is_libero_row(w)}


def test_study_cli_takes_policy_and_an_experiment_keeps_its_own(tmp_path):
    proto = tmp_path / "p.toml"
    proto.write_text('name = "p"\ndescription = "d"\nepisodes = 2\n\n'
                     '[[experiment]]\nname = "a"\nkind = "reach"\nworkcells = ["reach_can_72_119"]\n\n'
                     '[[experiment]]\nname = "b"\nkind = "reach"\nworkcells = ["frontier_bench"]\npolicy = "scripted"\n')
    r = CliRunner().invoke(app, ["study", str(proto), "--policy", "bc", "--dry-run", "--no-estimate"])
    assert r.exit_code == 0, r.output
    assert "bc" in r.output and "scripted" in r.output
    from twoterm_cli.running.experiments import Settings, load_protocol, plan_study

    study = plan_study(load_protocol(str(proto)), Settings(workcells=("frontier_bench",), policy="bc", workers=1))
    assert sorted((a.workcell, a.policy) for a in study.arms) == [("frontier_bench", "scripted"), ("reach_can_72_119", "bc")]
    bad = tmp_path / "q.toml"
    bad.write_text(proto.read_text().replace("reach_can_72_119", str(_edited(tmp_path, 'payload = "carton"', 'payload = "milk"'))))
    r = CliRunner().invoke(app, ["study", str(bad), "--policy", "bc", "--dry-run", "--no-estimate"])
    assert r.exit_code == 2 and "no shipped BC checkpoint for workcell 'other_task'" in r.output


def test_demos_come_from_the_workcells_own_scripted_policy(tmp_path):
    from twoterm_cli.policies.scripted import ScriptedArc
    from twoterm_cli.running.training import TrainingError, collect_demos, demo_episode
    from twoterm_cli.workcells.env import Workcell

    spec = load("second_policy")
    seed = 1_000_000  # a successful arc demo (kept in bc_bowl_arc.npz)
    d = collect_demos(spec, 1, seed_start=seed, workers=1)
    wc = Workcell(spec, backend="lean")
    try:
        ok, x, y = demo_episode(wc, ScriptedArc(), seed)  # the arc policy, not the default one
    finally:
        wc.close()
    assert ok and d.seeds == [seed]
    np.testing.assert_array_equal(d.obs, x)
    np.testing.assert_array_equal(d.act, y)
    other = _edited(tmp_path, 'policy = "scripted"', f'policy = "bc:{CKPT_DIR / "bc_can.npz"}"', "learned")
    with pytest.raises(TrainingError, match="demos come from its own scripted policy"):
        collect_demos(load(str(other)), 1, workers=1)


def test_show_prints_the_command_that_rebuilds_the_checkpoint():
    from twoterm_cli.running.training import train_command

    cmd = train_command(load_checkpoint(CKPT_DIR / "bc_bowl_arc.npz").meta)
    assert cmd.startswith("twoterm policy train --workcell second_policy --demos 200 --epochs 60 --seed 0 "
                          "--hidden 256,256 --chunk 10 --out ")
    r = CliRunner().invoke(app, ["policy", "show", str(CKPT_DIR / "bc_bowl_arc.npz"), "--json"])
    assert r.exit_code == 0 and json.loads(r.output)["demo_policy"] == "scripted_arc"
