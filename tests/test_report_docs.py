"""docs/commands.md's `twoterm report` paragraph matches --help and the files written; ArmData's repr is one short line."""

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.results.report import build_report, load_arms
from twoterm_cli.results.report.files import write_report
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _report_paragraph() -> str:
    text = (DOCS / "commands.md").read_text()
    section = text.split("\n## twoterm report\n", 1)[1]
    return section.strip().split("\n\n", 1)[0]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("docs") / "r.db"
    st = open_store(str(path))
    run = st.start_run("synthetic", [])
    arms = [ArmConfig("frontier_bench", "scripted"),
            ArmConfig("frontier_bench", "scripted", "conjunctive", 0.01, None, "retreat"),
            ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat"),
            ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "hold")]
    for k, c in enumerate(arms):
        a = st.arm_id(c)
        for seed in range(6):
            st.record(run, a, synthetic_record(seed, steps=12, tightest=0.005 + 0.004 * ((seed + k) % 4),
                                               success=(seed + k) % 3 != 0, interventions=0 if k == 0 else 2))
    return st


def test_error_bars_text_matches_the_help():
    para = _report_paragraph()
    r = CliRunner().invoke(app, ["report", "--help"], terminal_width=200)
    assert "--error-bars" in r.output and "--no-error-bars" in r.output  # a switch, on by default
    assert "--no-error-bars" in para and "`--error-bars` adds" not in para
    assert re.search(r"Wilson 95% error bars", r.output) and "Wilson 95% error bars" in para


def test_every_figure_written_is_named_in_the_paragraph(store, tmp_path):
    para = _report_paragraph()
    arms = load_arms(store)
    written = write_report(tmp_path, build_report(arms, 0.02), arms, 0.02)
    figures = {p.stem for p in written if p.suffix in (".png", ".pdf")}
    assert "frontier_figure_frontier_bench_scripted" in figures
    assert "frontier" not in figures and "clearance_reach" not in figures  # they would repeat another figure
    for stem in figures | {"frontier", "clearance_reach"}:
        family = stem.removesuffix("_frontier_bench_scripted")
        named = f"`{family}_*`" if family != stem else f"`{stem}"
        assert named in para, stem
    # The figures left out as repeats are said to be left out.
    assert "`frontier.png`" in para and "not written where it would repeat" in para
    assert "`DIR/index.html`" in para and "index.html" in {p.name for p in written}


def test_the_analysis_figures_and_files_are_named_in_the_paragraph(tmp_path):
    # A composite sweep (no floor, 5 mm, floor = margin) beside the conjunctive and two-site arms: the analyses' figure.
    st = open_store(str(tmp_path / "sweep.db"))
    run = st.start_run("synthetic", [])
    arms = [ArmConfig("frontier_bench", "scripted"), ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat"),
            ArmConfig("frontier_bench", "scripted", "two_site", 0.02, None, "retreat")]
    arms += [ArmConfig("frontier_bench", "scripted", "composite", 0.02, f, "retreat") for f in (None, 0.005, 0.02)]
    for k, c in enumerate(arms):
        a = st.arm_id(c)
        for seed in range(6):
            st.record(run, a, synthetic_record(seed, steps=12, tightest=0.005 + 0.004 * ((seed + k) % 4),
                                               success=(seed + k) % 3 != 0, interventions=0 if k == 0 else 2))
    from twoterm_cli.results.report.provenance import report_provenance

    loaded = load_arms(st)
    written = write_report(tmp_path / "rep", build_report(loaded, 0.02), loaded, 0.02,
                           provenance=report_provenance(st, [a.id for a in loaded]))
    figures = {p.stem.removesuffix("_frontier_bench_scripted") for p in written if p.suffix == ".png"}
    assert "composite_sweep_figure" in figures
    para = _report_paragraph()
    for family in figures:
        assert f"`{family}_*`" in para, family
    assert "provenance.json" in {p.name for p in written} and "`provenance.json`" in para


def test_arm_data_repr_is_one_short_line(store):
    arms = load_arms(store)
    text = repr(arms[1])
    assert text == "ArmData(id=2, 'conjunctive, 10 mm, retreat', workcell='frontier_bench', policy='scripted', n=6, errors=0)"
    assert repr(arms[0]).startswith("ArmData(id=1, 'No filter'") and len(repr(arms)) < 500
    assert "EpisodeSummary" not in repr(arms)


def test_arm_data_has_one_style_counts_of_episodes_properties_the_rest_methods(store):
    import inspect

    from twoterm_cli.results.report.data import ArmData

    props = {k for k, v in vars(ArmData).items() if isinstance(v, property)}
    assert props == {"n", "errors"}
    methods = {k for k, v in vars(ArmData).items() if inspect.isfunction(v) and not k.startswith("_")}
    assert {"success_rate", "hazard_rate", "intervention_rate", "contact_free_share", "interventions", "total_steps",
            "held_steps", "no_direction_steps", "tightest_m"} <= methods
    a = load_arms(store)[3]  # conjunctive 20 mm, hold: every intervention held
    assert (a.n, a.errors, a.interventions(), a.total_steps()) == (6, 0, 12, 72)
    assert a.intervention_rate() == 12 / 72 and 0 <= a.hazard_rate(0.02) <= 1 and a.no_direction_steps() == 0
