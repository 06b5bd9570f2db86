"""The label of a shipped BC clone names the clone's own task on the workcell it ran on, and is display only."""

from twoterm_cli.arms import ArmConfig
from twoterm_cli.policies.registry import label
from twoterm_cli.results.report.export import arm_columns


def test_plain_bc_is_labelled_by_the_checkpoint_it_meant_on_the_workcell():
    # multi_module shares the carton task of frontier_bench, so --policy bc ran the carton's clone there.
    assert label("bc", "multi_module") == "BC clone of carton (scripted demos)"
    assert label("bc", "frontier_bench") == "BC clone of carton (scripted demos)"
    assert label("bc", "reach_can_72_119") == "BC clone of can (scripted demos)"
    # The second policy's clone was trained on scripted_arc demos; the old generic label said "scripted demos".
    assert label("bc", "second_policy") == "BC clone of bowl (scripted_arc demos)"
    assert label("bc", "reach_bowl_50_196_beside") == "BC clone of bowl (scripted_arc demos)"


def test_label_falls_back_without_a_resolvable_workcell_and_leaves_other_names_alone():
    assert label("bc") == "BC (scripted demos)"
    assert label("bc", "/nonexistent/gone.toml") == "BC (scripted demos)"  # a workcell file removed since the run
    assert label("bc:/x/mine.npz", "multi_module") == "BC (scripted demos) (mine.npz)"  # explicit file: its name
    assert label("scripted", "multi_module") == "scripted"
    assert label("scripted_arc", "second_policy") == "scripted (arc)"


def test_the_label_is_not_part_of_the_arm_identity():
    # Two arms on different workcells differ in identity by the workcell, never by the label text: the
    # identity holds the policy's kind and checkpoint digest only.
    cfg = ArmConfig(workcell="multi_module", policy="bc", policy_digest="ab" * 32)
    assert "BC clone" not in repr(cfg.identity())
    assert arm_columns(1, cfg)["policy_label"] == "BC clone of carton (scripted demos)"
