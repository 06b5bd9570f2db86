"""Authoring a workcell: `workcells init` round trip, layout warnings, `show --json` derived geometry, `--png`."""

import json
import math

import pytest
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.workcells.derived import layout_warnings, module_geometry
from twoterm_cli.workcells.spec import builtin_names, load
from twoterm_cli.workcells.template import template


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


@pytest.mark.parametrize("name", builtin_names())
def test_template_loads_back_to_the_same_workcell(tmp_path, name):
    spec = load(name)
    p = tmp_path / f"{name}.toml"
    p.write_text(template(spec))
    back = load(str(p))
    assert back.to_data() == spec.to_data() and back.digest == spec.digest
    assert back.description == spec.description
    assert "# " in p.read_text() and "separation_mm" in p.read_text()


def test_init_writes_a_renamed_template_and_never_overwrites(tmp_path):
    new = tmp_path / "my_bench.toml"
    code, out = _cli("workcells", "init", "multi_module", new)
    assert code == 0, out
    mine, orig = load(str(new)), load("multi_module")
    assert mine.name == "my_bench"
    # The geometry, task and policy are the source's; the labels are the new workcell's to fill in.
    assert {**mine.to_data(), "name": "multi_module", "condition": orig.condition} == orig.to_data()
    assert mine.condition == "custom" and mine.description == "FILL IN: what my_bench is, in one line"
    assert "fill in its description and condition" in out
    code, out = _cli("workcells", "init", "frontier_bench", new)
    assert code == 2 and "already exists" in out
    code, out = _cli("workcells", "init", "frontier_bnch", tmp_path / "x.toml")
    assert code == 2 and "did you mean 'frontier_bench'" in out


def test_init_leaves_description_and_condition_marked_not_copied(tmp_path):
    new = tmp_path / "mine.toml"
    code, out = _cli("workcells", "init", "carried_soda_can", new)
    assert code == 0, out
    text, orig = new.read_text(), load("carried_soda_can")
    lines = text.splitlines()
    desc = next(i for i, line in enumerate(lines) if line.startswith("description = "))
    cond = next(i for i, line in enumerate(lines) if line.startswith("condition = "))
    # The values are not the source's (which the report would file under "carried"): a marked placeholder and custom.
    assert orig.description not in lines[desc] and lines[desc] == 'description = "FILL IN: what mine is, in one line"'
    assert lines[cond] == 'condition = "custom"' and orig.condition == "carried"
    # Each is marked by a comment above it that names the source's value, so the user sees what to replace.
    assert lines[desc - 2].startswith("# FILL IN:") and orig.description in lines[desc - 1]
    assert any(line.startswith("# FILL IN:") for line in lines[desc + 1:cond]) and '"carried"' in lines[cond - 1]
    # It still loads, and `workcells show` shows the placeholder as it stands.
    code, out = _cli("workcells", "show", new)
    assert code == 0 and "FILL IN: what mine is" in out, out
    # The template of a workcell itself (not init) still copies them: it is the same workcell written back.
    assert 'condition = "carried"' in template(orig)


def _edited(tmp_path, **repl):
    text = template(load("frontier_bench"))
    for old, new in repl.items():
        assert old in text, old
        text = text.replace(old, new)
    p = tmp_path / "w.toml"
    p.write_text(text)
    return load(str(p))


def test_layout_warnings(tmp_path):
    assert layout_warnings(load("frontier_bench")) == []
    # Beside the pick spot, the case 49 mm from it: the carton stands clear of the module (no warning).
    assert layout_warnings(load("fixed_bench_72")) == []
    under = _edited(tmp_path, **{"center_mm = [5, 0]": "center_mm = [-20, 200]"})
    assert any("from the place spot" in w for w in layout_warnings(under))
    far = _edited(tmp_path, **{"center_mm = [5, 0]": "center_mm = [450, 500]"})
    assert any("beyond its reach" in w for w in layout_warnings(far))
    drift = _edited(tmp_path, **{"center_mm = [5, 0]": "center_mm = [5, 540]", "# [layout]": "[layout]",
                                 "# x_mm = [-60, 60]": "x_mm = [-60, 60]", "# y_mm": "y_mm", "# yaw_deg = [-45": "yaw_deg = [-45"})
    assert any("off the bench" in w for w in layout_warnings(drift))


def test_route_distance_is_to_the_segment():
    spec = load("frontier_bench")  # route x = -20 from y -200 to 200; module centre at x = 5
    (g,) = module_geometry(spec)
    assert g.route_distance_m == pytest.approx(0.025)
    assert math.dist(*g.terminal_centers) == pytest.approx(0.050 + 0.008)


def test_show_json_derived_geometry_and_png(tmp_path):
    png = tmp_path / "top.png"
    code, out = _cli("workcells", "show", "frontier_bench", "--json", "--png", png)
    assert code == 0, out
    d = json.loads(out[out.index("{"):])
    dv = d["derived"]
    assert dv["payload_half_extent_mm"] == pytest.approx([18.0, 34.1], abs=0.15)  # the paper's carton
    m = dv["modules"][0]
    assert m["terminal_centers_mm"] == [[-24.0, 0.0], [34.0, 0.0]] and m["gap_mm"] == 50 and m["route_distance_mm"] == 25
    assert m["span"] == {"5": True, "10": True, "20": True, "30": True}  # 34.1 + rho >= 25
    assert dv["warnings"] == []
    raw = png.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and len(raw) > 20_000


def test_three_errors_in_a_file_print_three_lines(tmp_path):
    new = tmp_path / "bad.toml"
    assert _cli("workcells", "init", "frontier_bench", new)[0] == 0
    text = new.read_text()
    for old, bad in (('payload = "carton"', 'payload = "cartn"'), ("max_steps = 300", "max_steps = 0"),
                     ("place_radius_mm = 60", "place_radius_mm = -1")):
        assert f"\n{old}\n" in text
        text = text.replace(f"\n{old}\n", f"\n{bad}\n")
    new.write_text(text)
    r = CliRunner().invoke(app, ["workcells", "show", str(new)])
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 3, r.output
    for line, field in zip(lines, ("'payload'", "'max_steps'", "'task.place_radius_mm'")):
        assert line.startswith(f"error: {new}: field {field}: "), line  # each line names the file and its field


def test_problem_lines_leave_other_messages_one_line():
    from twoterm_cli.cli.common import problem_lines

    assert problem_lines("a.toml: 2 problems:\n  - field 'x': bad\n  - field 'y': worse") == [
        "a.toml: field 'x': bad", "a.toml: field 'y': worse"]
    assert problem_lines("no database at x.db\nrun an experiment first") == ["no database at x.db run an experiment first"]
    assert problem_lines("a.toml: field 'x': 2 problems:") == ["a.toml: field 'x': 2 problems:"]
