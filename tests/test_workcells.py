"""Workcell files: every built-in loads; invalid files fail naming the file and field."""

import textwrap

import pytest

from twoterm_cli.workcells.spec import DEFAULT_WORKCELL, WorkcellError, builtin_names, load

GOOD = textwrap.dedent(
    """
    name = "mine"
    description = "a test workcell"
    instruction = "pick up the carton"
    payload = "carton"
    max_steps = 50

    [task]
    pick_mm = [0, -200]
    place_mm = [0, 200]
    place_radius_mm = 60

    [[module]]
    center_mm = [0, 0]
    separation_mm = 50
    busbar_mm = [8, 24, 6]
    height_mm = 196
    """
)

CONDITIONS = {"fixed_bench_72", "fixed_bench_38", "frontier_bench", "narrow_pair", "multi_module", "held_out_layout",
              "second_policy", "reach_can_72_119", "reach_can_72_196", "reach_bar_50_196", "reach_bowl_50_196_route",
              "reach_bowl_50_196_beside"}


def test_builtins_present_and_load():
    assert CONDITIONS <= set(builtin_names())
    assert DEFAULT_WORKCELL == "frontier_bench"
    for name in builtin_names():
        s = load(name)
        assert s.name == name and s.modules and s.max_steps > 0
    assert len(load("multi_module").modules) == 3
    assert load("held_out_layout").layout is not None
    assert load("narrow_pair").modules[0].separation_m == pytest.approx(0.038)
    assert load("frontier_bench").modules[0].height_m == pytest.approx(0.196)


def test_user_file_and_units(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(GOOD)
    s = load(str(p))
    assert s.modules[0].separation_m == pytest.approx(0.050)
    assert s.modules[0].busbar_m == pytest.approx((0.008, 0.024, 0.006))
    assert s.describe()["module"][0]["separation_mm"] == pytest.approx(50)


def _bad(tmp_path, text, field):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(WorkcellError) as e:
        load(str(p))
    assert str(p) in str(e.value) and field in str(e.value), str(e.value)
    return str(e.value)


def test_missing_field(tmp_path):
    _bad(tmp_path, GOOD.replace('payload = "carton"\n', ""), "payload")
    _bad(tmp_path, GOOD.replace("height_mm = 196\n", ""), "module[0].height_mm")


def test_unknown_field_with_suggestion(tmp_path):
    msg = _bad(tmp_path, GOOD.replace("separation_mm = 50", "seperation_mm = 50\nseparation_mm = 50"), "module[0].seperation_mm")
    assert "did you mean 'separation_mm'" in msg


def test_separation_is_the_gap_between_facing_surfaces(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(GOOD)
    m = load(str(p)).modules[0]
    (x0, _), (x1, _) = m.terminal_centers_xy()
    # Centres are the gap plus one busbar width apart: facing surfaces 50 mm apart.
    assert x1 - x0 == pytest.approx(0.050 + 0.008)
    assert m.half_separation_m == pytest.approx(0.025)
    _bad(tmp_path, GOOD.replace("separation_mm = 50", "separation_mm = 0"), "module[0].separation_mm")


def test_every_problem_is_reported_at_once(tmp_path):
    text = GOOD.replace('payload = "carton"', 'payload = "cartn"').replace("max_steps = 50", "max_steps = 0")
    text = text.replace("place_radius_mm = 60", "place_radius_mm = -1").replace("height_mm = 196\n", "")
    text = text.replace("separation_mm = 50", "seperation_mm = 50")
    msg = _bad(tmp_path, text, "6 problems")
    for field in ("'payload'", "'max_steps'", "'task.place_radius_mm'", "'module[0].height_mm'",
                  "'module[0].seperation_mm'", "'module[0].separation_mm'"):
        assert field in msg, field


@pytest.mark.parametrize("old,new,field", [
    ("pick_mm = [0, -200]", "pick_mm = [100000, -200]", "task.pick_mm"),  # 100 m: off the bench
    ("place_mm = [0, 200]", "place_mm = [480, 580]", "task.place_mm"),  # on the bench, out of reach
    ("separation_mm = 50", "separation_mm = 1e12", "module[0].separation_mm"),
    ("place_radius_mm = 60", "place_radius_mm = 1e308", "task.place_radius_mm"),
    ("max_steps = 50", "max_steps = 9223372036854775807", "max_steps"),
    ("height_mm = 196", "height_mm = 5000", "module[0].height_mm"),
    ("center_mm = [0, 0]", "center_mm = [0, 620]", "module[0].center_mm"),  # busbar off the bench edge
    ("busbar_mm = [8, 24, 6]", "busbar_mm = [8, 24, 1e9]", "module[0].busbar_mm"),
])
def test_absurd_but_finite_values_are_refused(tmp_path, old, new, field):
    assert old in GOOD
    _bad(tmp_path, GOOD.replace(old, new), field)


def test_unreadable_files_are_named(tmp_path):
    with pytest.raises(WorkcellError, match="/dev/zero.*not a regular file"):
        load("/dev/zero")
    with pytest.raises(WorkcellError, match="a directory"):
        load(str(tmp_path))
    p = tmp_path / "latin1.toml"
    p.write_bytes(GOOD.replace("a test workcell", "caf\u00e9").encode("latin-1"))
    with pytest.raises(WorkcellError, match=f"{p}.*not UTF-8"):
        load(str(p))
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    with pytest.raises(WorkcellError, match="larger than"):
        load(str(big))
    with pytest.raises(WorkcellError, match="unknown workcell ''"):
        load("")


def test_digest_is_content_not_path(tmp_path, monkeypatch):
    p = tmp_path / "mine.toml"
    p.write_text(GOOD)
    monkeypatch.chdir(tmp_path)
    a, b = load(str(p)), load("mine.toml")
    assert a.source != b.source and a.digest == b.digest
    # A description or comment is a label; geometry is content.
    p.write_text(GOOD.replace("a test workcell", "renamed") + "\n# a comment\n")
    assert load(str(p)).digest == a.digest
    p.write_text(GOOD.replace("separation_mm = 50", "separation_mm = 120"))
    assert load(str(p)).digest != a.digest


def test_overlapping_busbars_between_modules(tmp_path):
    two = GOOD + textwrap.dedent(
        """
        [[module]]
        center_mm = [2, 0]
        separation_mm = 50
        busbar_mm = [8, 24, 6]
        height_mm = 196
        """
    )
    _bad(tmp_path, two, "module[1].center_mm")


def test_unknown_payload_and_policy(tmp_path):
    msg = _bad(tmp_path, GOOD.replace('payload = "carton"', 'payload = "cartn"'), "payload")
    assert "did you mean 'carton'" in msg
    # The policy's name is checked against the policy registry when an experiment plans (file and field named).
    from twoterm_cli.running.experiments import Settings

    p = tmp_path / "pol.toml"
    p.write_text(GOOD.replace("max_steps = 50", 'max_steps = 50\npolicy = "scripte"'))
    with pytest.raises(WorkcellError, match=f"{p}: field 'policy': .*did you mean 'scripted'"):
        Settings(workcells=(str(p),), workers=1).validate()


def test_bad_values(tmp_path):
    _bad(tmp_path, GOOD.replace("max_steps = 50", "max_steps = 0"), "max_steps")
    _bad(tmp_path, GOOD.replace("place_radius_mm = 60", "place_radius_mm = -1"), "task.place_radius_mm")
    _bad(tmp_path, GOOD.replace("busbar_mm = [8, 24, 6]", "busbar_mm = [8, 24]"), "module[0].busbar_mm")
    _bad(tmp_path, "name = ", "bad.toml")  # not TOML


def test_unknown_name_suggests():
    with pytest.raises(WorkcellError, match="did you mean 'frontier_bench'"):
        load("frontier_bnch")
