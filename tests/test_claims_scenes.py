"""The paper's claims read on the LIBERO workcells: the scene map, its verdicts from the libero_ arms, and its errors."""

import textwrap

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.results.report import load_arms
from twoterm_cli.results.report.claims import ClaimsError, claims_report, evaluate, load_claims, parse_claims
from twoterm_cli.results.stats import paired_difference_interval, wilson
from twoterm_cli.running.experiments.study import ProtocolError, load_protocol, parse_protocol
from twoterm_cli.store import open_store
from twoterm_cli.workcells.spec import builtin_names, load

from test_claims import HZ, SAFE, _arm


def _conj(wc, fb):
    return ArmConfig(wc, "scripted", "conjunctive", 0.02, None, fb, fallback_params={})


@pytest.fixture
def both(tmp_path):
    """One database with both studies' arms: the same configurations on home-built and LIBERO workcells, different outcomes."""
    path = tmp_path / "both.db"
    store = open_store(path)
    run = store.start_run("synthetic", [])
    # Frontier bench, 40 seeds. Home-built: retreat succeeds on 0-27, hold on 0-9 (-0.45).
    # LIBERO: retreat on 0-29, hold on 0-19 (-0.25: b = 10, c = 0).
    _arm(store, run, _conj("frontier_bench", "retreat"), {s: (s < 28, SAFE) for s in range(40)})
    _arm(store, run, _conj("frontier_bench", "hold"), {s: (s < 10, SAFE) for s in range(40)})
    _arm(store, run, _conj("libero_frontier_bench", "retreat"), {s: (s < 30, SAFE) for s in range(40)})
    _arm(store, run, _conj("libero_frontier_bench", "hold"), {s: (s < 20, HZ if s < 3 else SAFE) for s in range(40)})
    # Two fixed benches of each source, 10 seeds: home-built conjunctive 20 succeeds on 0-7, LIBERO on 0-2.
    for w, k in (("fixed_bench_72", 8), ("fixed_bench_38", 8), ("libero_fixed_bench_72", 3), ("libero_fixed_bench_38", 3)):
        _arm(store, run, _conj(w, "retreat"), {s: (s < k, SAFE) for s in range(10)})
    return path, store


def test_the_builtin_map_pairs_each_workcell_with_its_libero_twin():
    scene = load_claims("paper").scenes["libero"]
    home = [n for n in builtin_names() if load(n).libero is None]
    # Every home-built workcell is either mapped or listed without a counterpart, with the reason.
    assert set(scene.workcell) | set(scene.none) == set(home) and not set(scene.workcell) & set(scene.none)
    for w, twin in scene.workcell.items():
        a, b = load(w), load(twin)
        assert twin == f"libero_{w}" and b.libero is not None and a.condition == b.condition, w
        assert [m.separation_m for m in a.modules] == [m.separation_m for m in b.modules], w
        assert [m.height_m for m in a.modules] == [m.height_m for m in b.modules], w
    # Every workcell a claim names has its twin: no built-in claim is left out by the map.
    named = {w for c in load_claims("paper").claims for s in (c.arm, c.reference) if s for w in s.workcells}
    assert named <= set(scene.workcell)
    assert all(w.startswith(("carried_", "reach_")) for w in scene.none)


def test_a_claim_reads_the_libero_arms_in_the_libero_scenes(both):
    _, store = both
    arms = load_arms(store)
    home = {r.claim.id: r for r in evaluate(load_claims("paper"), arms)}
    lib = {r.claim.id: r for r in evaluate(load_claims("paper"), arms, scenes="libero")}
    # Hold against retreat, conjunctive 20 mm: the home-built arms by default, the libero_ arms with scenes = libero.
    h, l = home["hold_success_conjunctive"], lib["hold_success_conjunctive"]
    assert h.value == pytest.approx(-0.45) and h.interval == pytest.approx(paired_difference_interval(10, 18, 0, 12))
    assert l.value == pytest.approx(-0.25) and l.interval == pytest.approx(paired_difference_interval(20, 10, 0, 10))
    assert "n = 40" in l.test and l.verdict == "reproduced"  # [-0.380, -0.103] holds the paper's -0.281, below 0
    # Hazard: LIBERO hold 3/40 vs retreat 0/40; the home-built arms have none.
    assert lib["hold_hazard_conjunctive"].value == pytest.approx(3 / 40) and home["hold_hazard_conjunctive"].value == 0
    # condition = "fixed" pools only the scene's own benches: 16/20 home-built, 6/20 LIBERO (never the 22/40 of both).
    assert home["baselines_conjunctive_success"].value == pytest.approx(0.8)
    assert lib["baselines_conjunctive_success"].value == pytest.approx(0.3)
    assert lib["baselines_conjunctive_success"].interval == pytest.approx(wilson(6, 20))
    # A claim on a workcell with no arms reads not run, naming the LIBERO workcell it looked for.
    assert lib["narrow_hold_success"].verdict == "not run" and "libero_narrow_pair" in lib["narrow_hold_success"].test


def _file(tmp_path, scenes: str, claim_arm='workcell = "frontier_bench", predicate = "conjunctive", margin_mm = 20, fallback = "hold"'):
    text = textwrap.dedent(f"""
        [[claim]]
        id = "a"
        text = "t"
        source = "Sec. X"
        statistic = "rate"
        outcome = "success"
        paper = 0.5
        arm = {{ {claim_arm} }}
        """) + textwrap.dedent(scenes)
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_a_workcell_without_a_counterpart_is_not_run_with_the_reason(both, tmp_path):
    _, store = both
    path = _file(tmp_path, """
        [scenes.libero]
        workcell = { frontier_bench = "libero_frontier_bench" }
        none = { carried_bread = "the paper names no object" }
        """, 'workcell = "carried_bread", predicate = "none"')
    (r,) = evaluate(load_claims(str(path)), load_arms(store), scenes="libero")
    assert r.verdict == "not run" and r.test == "carried_bread has no libero counterpart: the paper names no object"
    path = _file(tmp_path, '[scenes.libero]\nworkcell = { frontier_bench = "libero_frontier_bench" }\n',
                 'workcell = "narrow_pair", predicate = "none"')
    (r,) = evaluate(load_claims(str(path)), load_arms(store), scenes="libero")
    assert r.verdict == "not run" and "narrow_pair has no libero counterpart" in r.test


@pytest.mark.parametrize("scenes, field", [
    ('[scenes.liber]\nworkcell = {}\n', "scenes.liber"),
    ('[scenes.libero]\nworkcells = {}\n', "scenes.libero.workcells"),
    ('[scenes.libero]\nworkcell = { frontier_bench = 3 }\n', "scenes.libero.workcell.frontier_bench"),
    ('[scenes.libero]\nworkcell = { frontier_bench = "libero_narrow_pair" }\n', "scenes.libero.workcell.frontier_bench"),
    ('[scenes.libero]\nworkcell = { frontier_bench = "narrow_pair" }\n', "scenes.libero.workcell.frontier_bench"),
    ('[scenes.libero]\nworkcell = { libero_frontier_bench = "libero_frontier_bench" }\n', "scenes.libero.workcell.libero_frontier_bench"),
    ('[scenes.libero]\nworkcell = { frontier_bench = "libero_frontier_bench" }\nnone = { frontier_bench = "x" }\n',
     "scenes.libero.none.frontier_bench"),
    ('[scenes.libero]\nnone = { carried_bread = "" }\n', "scenes.libero.none.carried_bread"),
    ("[scenes]\nlibero = 1\n", "scenes.libero"),
])
def test_a_bad_scene_map_is_one_line_naming_the_field(tmp_path, scenes, field):
    path = _file(tmp_path, scenes)
    with pytest.raises(ClaimsError) as exc:
        load_claims(str(path))
    assert str(exc.value).startswith(f"{path}: {field}:") and "\n" not in str(exc.value)
    r = CliRunner().invoke(app, ["claims", str(path), "--db", str(tmp_path / "absent.db")])  # refused before the database
    assert r.exit_code == 2 and field in r.output and "no database" not in r.output


def test_claims_command_reads_the_libero_scenes(both):
    db = str(both[0])
    env = {"COLUMNS": "400"}
    for args in (["claims", "paper", "--scenes", "libero"], ["claims", "paper-libero"]):
        r = CliRunner().invoke(app, [*args, "--db", db], env=env)
        assert r.exit_code == 0, r.output
        assert "scripted policies, libero scenes" in r.output and "-0.250 [" in r.output
        assert "frontier_bench -> libero_frontier_bench" in r.output
    r = CliRunner().invoke(app, ["claims", "paper", "--db", db], env=env)
    assert r.exit_code == 0 and "-0.450 [" in r.output and "libero scenes" not in r.output
    r = CliRunner().invoke(app, ["claims", "paper", "--scenes", "libro", "--db", db])
    assert r.exit_code == 2 and "scenes.libro: no such scene table (did you mean 'libero'?)" in r.output
    assert len(r.output.strip().splitlines()) <= 2


def test_paper_libero_ends_with_the_claims_in_the_libero_scenes(tmp_path, both):
    proto = load_protocol("paper-libero")
    assert (proto.claims, proto.claims_scenes) == ("paper", "libero")
    assert (load_protocol("paper").claims, load_protocol("paper").claims_scenes) == ("paper", None)
    (t,) = claims_report(load_arms(both[1]), "paper", "libero")
    assert t.title.endswith("(scripted policies, libero scenes)") and any(n.startswith("scenes: libero") for n in t.notes)
    assert all(r["scenes"] == "libero" for r in t.records)
    # A protocol's [claims] table is checked with the rest of the file, and its scene before anything runs.
    exp = {"name": "r", "kind": "reach", "workcells": ["frontier_bench"]}
    with pytest.raises(ProtocolError) as exc:
        parse_protocol({"claims": {"file": "paper", "scene": "libero"}, "experiment": [exp]}, "p.toml")
    assert str(exc.value).startswith("p.toml: claims.scene: unknown field")
    path = tmp_path / "p.toml"
    path.write_text('[claims]\nfile = "paper"\nscenes = "libro"\n[[experiment]]\nname = "r"\nkind = "reach"\nworkcells = ["frontier_bench"]\n')
    r = CliRunner().invoke(app, ["study", str(path), "--dry-run", "--no-estimate"])
    assert r.exit_code == 2 and f"{path}: claims: paper (built-in claims): scenes.libro: no such scene table" in r.output


def test_the_map_is_the_substitution_paper_libero_makes():
    # paper-libero replaces each experiment's workcells by their LIBERO twins: the claims' map is that same substitution
    # (the carried objects' three for three as a set; the reach table keeps only the rows with a twin).
    import tomllib

    from twoterm_cli._resources import protocols_dir

    scene = load_claims("paper").scenes["libero"]
    exps = {n: {e["name"]: e["workcells"] for e in tomllib.loads((protocols_dir() / f"{n}.toml").read_text())["experiment"]}
            for n in ("paper", "paper-libero")}
    for name, home in exps["paper"].items():
        libero = exps["paper-libero"][name]
        if name == "carried_objects":
            assert all(w in scene.none for w in home) and {load(w).condition for w in libero} == {"carried"} and len(libero) == 3
        elif name != "reach":
            assert [scene.workcell[w] for w in home] == libero, name


@pytest.mark.parametrize("protocol", ["paper", "paper-libero"])
def test_every_builtin_claim_finds_its_arms_in_the_protocols_plan(protocol):
    # The arms each protocol plans, with made-up outcomes (every statistic defined): no claim reads "not run", so in
    # the libero scenes every one of the 60 is evaluated on the libero_ arms, as on the home-built ones in paper.
    import numpy as np

    from twoterm_cli.results.report.claims import protocol_claims
    from twoterm_cli.results.report.data import ArmData, EpisodeSummary
    from twoterm_cli.running.experiments import Settings, plan_study

    proto = load_protocol(protocol)
    plan = plan_study(proto, Settings(workcells=("x",), workers=1), episodes=8)
    arms = []
    for i, c in enumerate(plan.arms):
        rng = np.random.default_rng(i)
        arms.append(ArmData(i + 1, c, {s: EpisodeSummary(bool(rng.random() < 0.6), float(rng.choice([0.005, 0.05])), 20,
                                                         0 if c.predicate == "none" else int(rng.integers(1, 5)),
                                                         tightest_contact_m=None if s % 2 else 0.004,
                                                         no_direction=int(c.fallback == "barrier_projection"))
                                       for s in plan.seeds[c.config_hash]}))
    res = evaluate(protocol_claims(proto.claims, proto.claims_scenes, proto.source), arms, scenes=proto.claims_scenes)
    assert len(res) == 60 and not [(r.claim.id, r.test) for r in res if r.verdict == "not run"]
    libero = {a.config.workcell for a in arms if a.config.workcell.startswith("libero_")}
    assert bool(libero) == (protocol == "paper-libero") and (not libero or len(libero) == len({a.config.workcell for a in arms}))


def test_report_reads_its_claims_in_the_scene_asked_for(tmp_path):
    db = tmp_path / "small.db"  # two LIBERO arms: a small report
    store = open_store(db)
    run = store.start_run("synthetic", [])
    _arm(store, run, _conj("libero_frontier_bench", "retreat"), {s: (s < 8, SAFE) for s in range(10)})
    _arm(store, run, _conj("libero_frontier_bench", "hold"), {s: (s < 4, SAFE) for s in range(10)})
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(tmp_path / "rep"), "--scenes", "libero", "--traces", "0"])
    assert r.exit_code == 0, r.output
    md = (tmp_path / "rep" / "claims_scripted.md").read_text()
    assert "libero scenes" in md and "-0.400 [" in md and "frontier_bench -> libero_frontier_bench" in md
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(tmp_path / "bad"), "--scenes", "nope"])
    assert r.exit_code == 2 and "scenes.nope: no such scene table" in r.output and not (tmp_path / "bad").exists()


def test_the_built_in_claims_load_where_libero_is_not_installed():
    # Every report reads the built-in claims file; its LIBERO map must be checked without loading a LIBERO
    # workcell, which needs the libero extra (a plain `pip install .`: the README's first command).
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        from twoterm_cli.workcells import libero_tasks

        def absent():
            raise libero_tasks.LiberoUnavailable("LIBERO is not installed")

        libero_tasks._libero_package_dir = absent
        from twoterm_cli.results.report.claims import load_claims
        from twoterm_cli.workcells.spec import load
        try:
            load("libero_frontier_bench")
        except Exception as exc:
            print("libero workcell refused:", type(exc).__name__)
        cs = load_claims("paper")
        print(len(cs.claims), sorted(cs.scenes))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "libero workcell refused" in out.stdout  # the stand-in for a missing LIBERO took effect
    assert out.stdout.strip().endswith("60 ['libero']")


def test_a_database_of_libero_arms_reads_the_claims_in_the_libero_scenes_by_default(tmp_path, both):
    from twoterm_cli.results.report.claims import arms_scene

    db = tmp_path / "libero.db"  # LIBERO arms only, as a paper-libero study stores
    store = open_store(db)
    run = store.start_run("synthetic", [])
    _arm(store, run, _conj("libero_frontier_bench", "retreat"), {s: (s < 8, SAFE) for s in range(10)})
    _arm(store, run, _conj("libero_frontier_bench", "hold"), {s: (s < 4, SAFE) for s in range(10)})
    cs = load_claims("paper")
    assert arms_scene(load_arms(store), cs) == "libero"
    assert arms_scene(load_arms(both[1]), cs) is None  # both sources: the home-built default, as before
    env = {"COLUMNS": "400"}
    r = CliRunner().invoke(app, ["claims", "paper", "--db", str(db)], env=env)
    assert r.exit_code == 0 and "libero scenes" in r.output and "-0.400 [" in r.output, r.output
    assert "note: the claims are read on the libero workcells" in r.output
    r = CliRunner().invoke(app, ["claims", "paper", "--db", str(db), "--scenes", "home-built"], env=env)
    assert r.exit_code == 0 and "libero scenes" not in r.output and "note:" not in r.output, r.output
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(tmp_path / "rep"), "--traces", "0"], env=env)
    assert r.exit_code == 0 and "note: the claims table reads the libero workcells" in r.output, r.output
    md = (tmp_path / "rep" / "claims_scripted.md").read_text()
    assert "libero scenes" in md and "-0.400 [" in md
    r = CliRunner().invoke(app, ["claims", "paper", "--db", str(both[0])], env=env)  # mixed: home-built, no note
    assert r.exit_code == 0 and "-0.450 [" in r.output and "note:" not in r.output
    r = CliRunner().invoke(app, ["report", "--db", str(db)], env=env)  # no --out: no claims table, so no note
    assert r.exit_code == 0 and "note: the claims" not in r.output, r.output
