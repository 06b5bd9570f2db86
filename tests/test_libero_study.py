"""The paper's protocol on the LIBERO workcells: `twoterm study paper-libero` validates, plans and estimates."""

import tomllib

from typer.testing import CliRunner

from twoterm_cli._resources import protocols_dir
from twoterm_cli.cli import app
from twoterm_cli.running.experiments import Settings, estimate, load_protocol, plan_study
from twoterm_cli.workcells.spec import builtin_names, load


def _experiments(name):
    return tomllib.loads((protocols_dir() / f"{name}.toml").read_text())["experiment"]


def test_paper_libero_has_every_experiment_of_paper_on_libero_workcells():
    libero, paper = _experiments("paper-libero"), _experiments("paper")
    assert [e["name"] for e in libero] == [e["name"] for e in paper]
    for a, b in zip(libero, paper):
        same = {k: v for k, v in a.items() if k != "workcells"}
        assert same == {k: v for k, v in b.items() if k != "workcells"}, a["name"]  # kinds, margins, counts
        for w in a["workcells"]:
            assert w in builtin_names() and load(w).libero is not None, (a["name"], w)
    reach = next(e for e in libero if e["kind"] == "reach")
    assert len(reach["workcells"]) < len(next(e for e in paper if e["kind"] == "reach")["workcells"])


def test_paper_libero_dry_run_plans_it():
    r = CliRunner().invoke(app, ["study", "paper-libero", "--dry-run", "--no-estimate"], env={"COLUMNS": "400"})
    assert r.exit_code == 0, r.output
    for e in _experiments("paper-libero"):
        assert e["name"] in r.output
    assert "distinct arms" in r.output and "shared between experiments" in r.output
    plan = plan_study(load_protocol("paper-libero"), Settings(workcells=("x",), workers=1))
    assert {a.workcell for a in plan.arms} <= {n for n in builtin_names() if n.startswith("libero_")}
    assert plan.episodes > 20000  # 192 per arm, as the paper's protocol


def test_paper_libero_estimate_answers_from_a_short_sample():
    """The dry run's estimate: one seed of the largest trunk group, simulated for real (a 5-step cap)."""
    plan = plan_study(load_protocol("paper-libero"), Settings(workcells=("x",), workers=1, max_steps=5), episodes=1)
    est = estimate(plan, samples=1)
    assert est.sample_arm_episodes > 10 and est.sample_seconds > 0  # the frontier bench's group: many arms
    assert est.seconds > 0 and est.per_arm_episode_s > 0
