"""Defects found by reading the shipped report (issue 25, part 5), each pinned by a test."""

import csv
import io
import re
from pathlib import Path

import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.results.report import build_report, load_arms
from twoterm_cli.results.report.compare import pct, pp
from twoterm_cli.results.report.files import write_report
from twoterm_cli.results.report.figure import occupancy_figure
from twoterm_cli.results.report.render import to_csv
from twoterm_cli.results.report.tables import fallback_tables
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

DOCS = Path(__file__).resolve().parents[1] / "docs"
WC = "frontier_bench"


def test_occupancy_figure_counts_the_experiments_episodes_not_every_arms():
    from twoterm_cli.results.report.data import ArmData, EpisodeSummary

    ep = EpisodeSummary(True, 0.05, 10, 0)
    counting = ArmData(1, ArmConfig("fixed_bench_72", "scripted"), {s: ep for s in range(3)},
                       activations={("conjunctive", 0.02): 2}, activation_seeds={0: {("conjunctive", 0.02): 2}})
    other = ArmData(2, ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat"), {s: ep for s in range(50)})
    fig = occupancy_figure([counting, other])
    assert "(n = 3 episodes, 30 steps)" in fig.axes[0].get_title()


def test_percentages_never_mix_precisions_for_one_value():
    assert pct(0.000999) == pct(0.001) == "0.1%"  # not "0.100%" beside "0.1%"
    assert pct(0.00094) == "0.094%" and pct(0.0000999) == pct(0.0001) == "0.010%" and pct(0.0002) == "0.020%" and pct(0) == "0.0%"
    assert pct(0.2345) == "23.4%" or pct(0.2345) == "23.5%"
    assert pp(0.0999) == "+0.1" and pp(0.054) == "+0.054" and pp(-1.26) == "-1.3"


@pytest.fixture
def params_db(tmp_path):
    store = open_store(tmp_path / "p.db")
    run = store.start_run("synthetic", [])
    base = store.arm_id(ArmConfig(WC, "scripted"))
    arms = [store.arm_id(ArmConfig(WC, "scripted", "composite", 0.02, 0.005, "retreat", fallback_params={"min_speed": 0.3}))]
    for alpha in (0.5, 0.9):
        arms.append(store.arm_id(ArmConfig(WC, "scripted", "composite", 0.02, 0.005, "barrier_projection",
                                           fallback_params={"alpha": alpha, "iterations": 3})))
    for to_boundary in (False, True):
        arms.append(store.arm_id(ArmConfig(WC, "scripted", "composite", 0.02, 0.005, "sampled_search",
                                           fallback_params={"to_boundary": to_boundary})))
    for s in range(6):
        store.record(run, base, synthetic_record(s, steps=20, tightest=0.015 if s < 2 else 0.04))
        for a in arms:
            store.record(run, a, synthetic_record(s, steps=20, tightest=0.04, interventions=1))
    return store


def test_arms_differing_only_in_a_fallback_parameter_differ_in_the_csv(params_db):
    (t,) = fallback_tables(load_arms(params_db), 0.020)
    rows = list(csv.DictReader(io.StringIO(to_csv(t))))
    barrier = [r for r in rows if r["fallback"] == "barrier_projection"]
    search = [r for r in rows if r["fallback"] == "sampled_search"]
    assert sorted(float(r["fallback_alpha"]) for r in barrier) == [0.5, 0.9]
    assert sorted(r["fallback_to_boundary"] for r in search) == ["false", "true"]
    # Beside their arm ids, the two barrier rows differ in exactly the column of the parameter that differs.
    differ = {k for k in barrier[0] if barrier[0][k] != barrier[1][k]}
    assert "fallback_alpha" in differ and "horizon" in rows[0]
    # The same fallback columns in every row, unfiltered included, beside the arm's other settings.
    cols = list(rows[0])
    assert cols.index("horizon") < cols.index("fallback_alpha") < cols.index("success_k")
    assert rows[0]["fallback"] == "" and rows[0]["fallback_alpha"] == ""


def test_index_html_names_only_files_in_its_folder(params_db, tmp_path):
    arms = load_arms(params_db)
    out = tmp_path / "rep"
    write_report(out, build_report(arms, 0.020), arms, 0.020)
    for folder in (out, DOCS / "paper_report", DOCS / "paper_report_bc"):
        html = (folder / "index.html").read_text()
        named = {n.strip() for m in re.finditer(r'<p class="files">files: ([^<]*)</p>', html) for n in m.group(1).split(",")}
        assert named, folder
        missing = sorted(n for n in named if not (folder / n).is_file())
        assert not missing, (folder, missing[:5])


def _md_rows(text: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("| ") and not line.startswith("|---")]


def test_docs_numbers_are_the_committed_reports():
    # docs/workcells.md's unfiltered table: success and 20 mm hazard per workcell are the paper report's reach table.
    reach = {r[0]: r for r in _md_rows((DOCS / "paper_report" / "reach.md").read_text())[1:]}
    text = (DOCS / "workcells.md").read_text()
    table = text[text.index("| workcell | policy | success | 20 mm hazard"):]
    rows = _md_rows(table[: table.index("\n\n")])[1:]
    assert len(rows) >= 8  # the fixed benches are in docs/workcells.md, "The fixed benches", not in this table
    for r in rows:
        assert (r[2], r[3]) == (reach[r[0]][6], reach[r[0]][7]), r[0]
    # The carried objects' 10 mm hazard is the carried table's unfiltered row (the paper's 10 mm allowance there).
    carried = {r[1]: r for r in _md_rows((DOCS / "paper_report" / "carried.md").read_text())[1:] if r[3] == "No filter"}
    assert len(carried) == 3 and set(carried) <= {r[0] for r in rows}
    for r in rows:
        if r[0] in carried:
            assert (r[2], r[5]) == (carried[r[0]][4], carried[r[0]][5]), r[0]
    # docs/report.md's paper-protocol tables are the report's rows, in its order (no row left out between).
    doc = (DOCS / "report.md").read_text()
    occ = doc[doc.index("**Excess-region occupancy on the six fixed benches"):]
    assert _md_rows(occ[: occ.index("\n\n", occ.index("| Predicate"))]) == _md_rows((DOCS / "paper_report" / "occupancy.md").read_text())
    noise = doc[doc.index("**Sensitivity to standing errors in the measured clearance (frontier_bench, n = 192)**"):]
    noise = _md_rows(noise[: noise.index("\n\n", noise.index("| Filter"))])
    full = _md_rows((DOCS / "paper_report" / "noise_frontier_bench_scripted.md").read_text())
    keep = [full[0].index(c) for c in noise[0]]
    assert noise == [[r[i] for i in keep] for r in full]
    # "The fallback comparison at 192 episodes": its rows are the paper report's frontier-bench fallback rows, number for number.
    fb = doc[doc.index("## The fallback comparison at 192 episodes"):]
    fb = _md_rows(fb[fb.index("| Predicate"): fb.index("\n\n", fb.index("| Predicate"))])
    report = _md_rows((DOCS / "paper_report" / "fallback_frontier_bench_scripted.md").read_text())
    assert fb[0] == report[0] and len(fb) == 6
    assert all(r in report for r in fb[1:]), [r for r in fb[1:] if r not in report]


def test_a_real_run_shows_the_committed_full_report():
    # docs/report.md's "A real run" embeds the paper report's frontier-bench table as the report writes it (n and
    # paired-difference columns, no fallback rows), and every image docs/report.md shows is a committed file.
    doc = (DOCS / "report.md").read_text()
    real = doc[doc.index("## A real run"): doc.index("## The paper protocol at its own counts")]
    shown = _md_rows(real[real.index("| Predicate"): real.index("\n\n", real.index("| Predicate"))])
    assert shown == _md_rows((DOCS / "paper_report" / "frontier_frontier_bench_scripted.md").read_text())
    assert "d success [95% CI]" in shown[0] and not {"hold", "sampled search"} & {r[3] for r in shown[1:]}
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", doc)
    assert images and all((DOCS / i).is_file() for i in images), [i for i in images if not (DOCS / i).is_file()]
    assert "example_report" not in doc and not (DOCS / "example_report").exists()
