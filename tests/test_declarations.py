"""Predicates and fallbacks are declarations: parameters, validation, options, labels and identity come from them.

The pinned hashes were computed at main before the parameters became
declarations (commit 8707d92): an arm planned the same way must keep its
stored identity, or every stored episode would stop being reused.
"""

from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.errors import InputError, UnknownName
from twoterm_cli.running.experiments import Settings, fallback, frontier, noise
from twoterm_cli.filter import registry
from twoterm_cli.filter.fallbacks import BarrierProjection, Retreat, SampledSearch
from twoterm_cli.filter.params import parameters
from twoterm_cli.filter.predicates import Composite, SingleTerminal

PINNED = {
    "fallback_all": [
        "7597d026151354a62de2c0f57d0aec6822d0742f8ae6932cfcbfdec5f6523276",
        "336a18317fb27e6fed3020527b074303d5606d0716773d106dcfd5737e51023f",
        "4d4bab2943487025e3de12cfa5fe571ee88acd3adf970c1ddff2cbaa4420d273",
        "210ebe4b30ffb26e16d4e1043128d4015075691a63a15477be1a5984ab059ea7",
        "abe8b0b30b8b87b591f8dce973be7946816b7088b3f22c058c99cc47575efb67",
    ],
    "fallback_barrier": [
        "7597d026151354a62de2c0f57d0aec6822d0742f8ae6932cfcbfdec5f6523276",
        "99fab34a1328e4d8b25ab77ecf05149dfe25f726e460d9883d7e0396f7640a43",
    ],
    "fallback_search": [
        "7597d026151354a62de2c0f57d0aec6822d0742f8ae6932cfcbfdec5f6523276",
        "2997e1b619ac3b6a95be97abdb78c620ddde5db23376ea037644682164609765",
        "9aa1eed52b284514145cc01265c000f32cb522a7a14317a8fc1a39dd17a6c4be",
    ],
    "frontier": [
        "7597d026151354a62de2c0f57d0aec6822d0742f8ae6932cfcbfdec5f6523276",
        "dc3fa5bc6fd491bac24e784c23734f0e7237366364b1ec2f946bab3bfe7bc38e",
        "620f7266e3313ca129886fbeefa8f18b5f980465c47bdffc04265cea2b8a5c65",
    ],
    "frontier_contact": [
        "7597d026151354a62de2c0f57d0aec6822d0742f8ae6932cfcbfdec5f6523276",
        "7dc9b4d70d8a47969b50bb1222de3391cc28706edf38fd8c7518ee5c6c91c3c7",
    ],
    "noise": [
        "7597d026151354a62de2c0f57d0aec6822d0742f8ae6932cfcbfdec5f6523276",
        "d3929d8921fd530478241a8f976765ef53e1366e020c82930044e35956d9b0d3",
        "5f5f2d8133420c3a01ff5637636b070c21432a61048043e6dd9910d6068d8a9a",
        "f21e8c97a16e677e6d60bd01acdfc9f5aa6fca464ebb2903be98c0528970774c",
    ],
}


def _plans():
    s = Settings(workcells=("frontier_bench",), episodes=1, workers=1)
    return {
        "fallback_all": fallback(s, "conjunctive", 0.02, ["hold", "retreat", "sampled_search", "barrier_projection"]),
        "fallback_barrier": fallback(s, "conjunctive", 0.02, ["barrier_projection"], alpha=0.25, barrier_iterations=2),
        "fallback_search": fallback(s, "composite", 0.02, ["sampled_search", "retreat"], 0.005, search_to_boundary=True),
        "frontier": frontier(s, "composite", [0.01, 0.02], [0.005], "hold"),
        "frontier_contact": frontier(s, "contact", [], [None]),
        "noise": noise(s, "two_site", 0.01, [0.01], [0.01]),
    }


def _pinned_hash(a):
    # The workcell file, its step cap, checkpoint digests and the simulation version change for reasons of
    # their own; what this pins is everything the planners and the fallback declarations put in the arm.
    return replace(a, workcell_spec={}, max_steps=None, sim_version="pinned", policy_digest="").config_hash


def test_planned_arms_keep_the_identity_they_had_before_the_declarations():
    got = {k: [_pinned_hash(a) for a in p.arms] for k, p in _plans().items()}
    assert got == PINNED


def test_new_spellings_plan_the_same_arms_as_the_older_options():
    s = Settings(workcells=("frontier_bench",), episodes=1, workers=1)
    old = fallback(s, "conjunctive", 0.02, ["barrier_projection"], alpha=0.25, barrier_iterations=2)
    given = [registry.Given("--fallback-param alpha", "alpha", "0.25", text=True),
             registry.Given("--fallback-param barrier.iterations", "barrier.iterations", "2", text=True)]
    assert [a.config_hash for a in fallback(s, "conjunctive", 0.02, ["barrier"], None, given).arms] == \
        [a.config_hash for a in old.arms]
    # An integer written for a float parameter is stored as the float: the identity does not depend on the spelling.
    one = fallback(s, "conjunctive", 0.02, ["barrier"], None, {"alpha": 1})
    assert one.arms[1].fallback_params["alpha"] == 1.0 and isinstance(one.arms[1].fallback_params["alpha"], float)
    assert one.arms[1].config_hash == fallback(s, "conjunctive", 0.02, ["barrier"], alpha=1.0).arms[1].config_hash
    # frontier and noise take the fallback's parameters too (before, only their defaults could run).
    f = frontier(s, "conjunctive", [0.02], [None], "retreat", {"min_speed": 0.5})
    n = noise(s, "two_site", 0.01, [0.01], [], None, "search", {"sampled_search": {"to_boundary": True}})
    assert f.arms[1].fallback_params == {"min_speed": 0.5}
    assert all(a.fallback_params == {"to_boundary": True} for a in n.arms if a.filtered)


def test_every_registered_kind_is_a_declaration():
    for e in [*registry.PREDICATES.values(), *registry.FALLBACKS.values()]:
        for p in parameters(e.cls):
            assert p.kind in (float, int, bool), (e.name, p.name)
            assert p.help, f"{e.name}.{p.name} has no help"
    for e in registry.FALLBACKS.values():
        stored = e.make().params()
        assert stored == {"name": e.name, **{p.name: p.default for p in e.params}}
    # The predicates' arm fields come from the declaration, not from flags.
    assert [e.name for e in registry.PREDICATES.values() if not e.takes_margin] == ["contact"]
    assert [e.name for e in registry.PREDICATES.values() if e.takes_floor] == ["composite"]
    assert registry.predicate("composite").make(0.02, 0.005) == Composite(0.02, 0.005)
    assert registry.predicate("single").make(0.02) == SingleTerminal(0.02)


@pytest.mark.parametrize("make, needle", [
    (lambda: BarrierProjection(alpha=0.0), "alpha must be a number in (0, 1], got 0.0"),
    (lambda: BarrierProjection(iterations=21), "iterations must be an integer in 1..20, got 21"),
    (lambda: BarrierProjection(iterations=2.0), "iterations must be an integer"),
    (lambda: Retreat(min_speed=-1), "min_speed must be a number > 0"),
    (lambda: SampledSearch(to_boundary=1), "to_boundary must be true or false, got 1"),
    (lambda: Composite(0.02, 0.03), "floor phi must not exceed the margin rho"),
    (lambda: Composite(float("nan")), "rho must be a number >= 0 (metres)"),
    (lambda: SingleTerminal(0.02, terminal=2), "terminal must be an integer in 0..1"),
])
def test_validation_comes_from_the_declaration(make, needle):
    with pytest.raises(ValueError) as exc:
        make()
    assert needle in str(exc.value)


def test_resolve_params_names_the_option_and_refuses_what_would_be_ignored():
    with pytest.raises(UnknownName, match=r"--fallback-param alpah: no fallback has a parameter 'alpah' \(did you mean 'alpha'\?\)"):
        registry.resolve_params(["barrier_projection"], [registry.Given("--fallback-param alpah", "alpah", "1", True)])
    with pytest.raises(UnknownName, match="fallback retreat has no parameter 'alpha'"):
        registry.resolve_params(["retreat"], {"retreat.alpha": 0.3})
    with pytest.raises(InputError, match=r"--fallback-param alpha: alpha must be a number in \(0, 1\], got '2'"):
        registry.resolve_params(["barrier_projection"], [registry.Given("--fallback-param alpha", "alpha", "2", True)])
    with pytest.raises(InputError, match="alpha applies to barrier_projection, which the fallbacks run .hold. do not include"):
        registry.resolve_params(["hold"], {"alpha": 0.3})
    # A default value for a fallback not run changes nothing, as before (scripts pass --alpha 0.5 with any list).
    assert registry.resolve_params(["hold"], {"alpha": 0.5}) == {"hold": {}}


def test_labels_show_every_parameter_that_differs_from_its_default():
    bp = registry.fallback("barrier")
    assert bp.label_for(BarrierProjection().params()) == "barrier projection"
    assert bp.label_for(BarrierProjection().params(), headline=True) == "barrier projection (alpha 0.5)"
    # Two arms that differ only in iterations no longer share a label.
    assert bp.label_for(BarrierProjection(iterations=1).params()) == "barrier projection (iterations 1)"
    assert registry.fallback("search").label_for({"to_boundary": True}) == "sampled search (to boundary)"
    # Older arms kept to_boundary and alpha in extra: the declaration reads them there.
    assert registry.fallback("search").stored({}, {"to_boundary": True, "instruction": "x"}) == {"to_boundary": True}


def test_cli_fallback_param_errors_are_one_line_exit_2(tmp_path):
    db = str(tmp_path / "x.db")
    for args, needle in [
        (["fallback", "--fallback-param", "alpha=2"], "--fallback-param alpha: alpha must be a number in (0, 1]"),
        (["fallback", "--fallback-param", "alpha"], "expected NAME=VALUE"),
        (["fallback", "--fallbacks", "hold", "--alpha", "0.3"], "--alpha applies to barrier_projection"),
        (["fallback", "--fallbacks", "retreat", "--search-to-boundary"], "--search-to-boundary applies to sampled_search"),
        (["frontier", "--fallback-param", "speed=1"], "no fallback has a parameter 'speed'"),
        (["noise", "--fallback", "barrier", "--fallback-param", "iterations=0"], "iterations must be an integer in 1..20"),
    ]:
        r = CliRunner().invoke(app, [*args, "-n", "1", "--db", db])
        lines = [x for x in r.output.splitlines() if x.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and needle in lines[0], (args, r.output)
    assert not (tmp_path / "x.db").exists()


def test_help_lists_the_declared_parameters_and_keeps_the_older_options():
    out = CliRunner().invoke(app, ["fallback", "--help"], terminal_width=200).output
    for p in ("--fallback-param", "--alpha", "--barrier-iterations", "--search-to-boundary", "min_speed", "target_floor"):
        assert p in out, p
    for cmd in ("frontier", "noise"):
        assert "--fallback-param" in CliRunner().invoke(app, [cmd, "--help"], terminal_width=200).output


def _study(extra: str, kind: str = "fallback") -> str:
    head = {"fallback": 'fallbacks = ["barrier", "search"]\nmargin_mm = 20',
            "frontier": "margins_mm = [20]", "noise": "margin_mm = 10\nterminal_sigma_mm = [10]"}[kind]
    return f'[[experiment]]\nname = "x"\nkind = "{kind}"\nworkcells = ["frontier_bench"]\npredicate = "conjunctive"\n{head}\n{extra}\n'


def test_study_files_set_declared_parameters_by_their_keys_and_aliases():
    import tomllib

    from twoterm_cli.running.experiments.study import ProtocolError, parse_protocol, plan_study

    s = Settings(workcells=("frontier_bench",), episodes=1, workers=1)

    def hashes(text):
        plan = plan_study(parse_protocol(tomllib.loads(text), "t.toml"), s)
        return sorted(a.config_hash for a in plan.arms)

    lib = sorted(a.config_hash for a in fallback(s, "conjunctive", 0.02, ["barrier", "search"], alpha=0.9,
                                                 barrier_iterations=2, search_to_boundary=True).arms)
    assert hashes(_study("alpha = 0.9\nbarrier_iterations = 2\nsearch_to_boundary = true")) == lib
    assert hashes(_study("fallback_params = { alpha = 0.9, barrier = { iterations = 2 }, to_boundary = true }")) == lib
    # frontier and noise take them too.
    f = plan_study(parse_protocol(tomllib.loads(_study('fallback = "retreat"\nfallback_params = { min_speed = 0.4 }', "frontier")), "t"), s)
    assert {a.fallback_params["min_speed"] for a in f.arms if a.filtered} == {0.4}
    for extra, needle in [
        ("fallback_params = { alpha = 1.5 }", "experiment 'x' (fallback): fallback_params.alpha: alpha must be a number in (0, 1], got 1.5"),
        ('alpha = "0.3"', "experiment 'x' (fallback): alpha: alpha must be a number in (0, 1], got '0.3'"),
        ("fallback_params = { speed = 1 }", "fallback_params.speed: no fallback has a parameter 'speed'"),
        ("fallback_params = { min_speed = 0.4 }", "fallback_params.min_speed applies to retreat, which the fallbacks run"),
        ("fallback_params = 3", "experiment[0] (x).fallback_params: invalid value 3"),
    ]:
        with pytest.raises(ProtocolError) as exc:
            plan_study(parse_protocol(tomllib.loads(_study(extra)), "t.toml"), s)
        assert needle in str(exc.value) and "\n" not in str(exc.value), str(exc.value)


def test_two_different_values_for_one_parameter_are_refused_naming_both():
    with pytest.raises(InputError, match=r"--fallback-param alpha and --alpha both set barrier_projection.alpha, to 0.25 and 0.3"):
        registry.resolve_params(["barrier_projection"], [registry.Given("--fallback-param alpha", "alpha", "0.25", True),
                                                         registry.Given("--alpha", "barrier_projection.alpha", 0.3)])
    # The same value twice is one value.
    assert registry.resolve_params(["barrier_projection"], {"alpha": 0.3, "barrier_projection.alpha": 0.3}) == \
        {"barrier_projection": {"alpha": 0.3}}
    # An unknown fallback prefix names where it was given.
    with pytest.raises(UnknownName, match=r"^fallback_params.nosuch.alpha: unknown fallback 'nosuch'"):
        registry.resolve_params(["barrier_projection"], registry.given({"nosuch": {"alpha": 1}}, "fallback_params."))
    r = CliRunner().invoke(app, ["fallback", "--fallback-param", "alpha=0.25", "--alpha", "0.3", "-n", "1", "--db", "/nonexistent/x.db"])
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "both set barrier_projection.alpha" in lines[0], r.output


def test_a_workcells_problems_inside_a_study_keep_their_experiment_and_file(tmp_path):
    import tomllib

    from twoterm_cli.running.experiments.study import ProtocolError, parse_protocol, plan_study

    bad = tmp_path / "wc.toml"
    bad.write_text((Path(__file__).parents[1] / "workcells" / "frontier_bench.toml").read_text()
                   .replace("separation_mm = 50", "separation_mm = -5").replace("height_mm = 196", "height_mm = -9"))
    text = _study("", "frontier").replace('workcells = ["frontier_bench"]', f'workcells = ["{bad}"]')
    with pytest.raises(ProtocolError) as e:
        plan_study(parse_protocol(tomllib.loads(text), "p.toml"), Settings(workcells=("frontier_bench",), episodes=1, workers=1))
    from twoterm_cli.cli.common import problem_lines

    lines = problem_lines(str(e.value))
    assert len(lines) >= 2, lines
    assert all(x.startswith(f"p.toml: experiment 'x' (frontier): {bad}") for x in lines), lines
