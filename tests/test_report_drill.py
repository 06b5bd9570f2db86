"""The report's per-arm episode tables (results/report/drill.py): numbers against sqlite3, links to embedded traces, the cap."""

import re
import sqlite3
from html.parser import HTMLParser

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.running.build import fallback_params
from twoterm_cli.cli import app
from twoterm_cli.results.report import load_arms
from twoterm_cli.results.report.drill import TRACE_POINTS, _Steps, _spans, _X0, _X1, episode_drill, references, trace_svg
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

A = 0.020
PLAIN = ArmConfig("frontier_bench", "scripted")
CONJ = ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat", fallback_params=fallback_params("retreat"))
HOLD = ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "hold", fallback_params=fallback_params("hold"))
# Per seed 0..11: (success, tightest pair clearance m) of each arm. Unfiltered: hazard on seeds 0-5;
# conjunctive/retreat: hazard on 0 and 6 (6 is discordant the other way), success lost on 7; hold: hazard on 0-3.
SPEC = {
    "plain": [(True, 0.012 if s < 6 else 0.040) for s in range(12)],
    "conj": [(s != 7, 0.010 if s in (0, 6) else 0.045) for s in range(12)],
    "hold": [(s % 2 == 0, 0.008 + 0.001 * s if s < 4 else 0.050) for s in range(12)],
}


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("drill") / "d.db"
    store = open_store(str(path))
    run = store.start_run("synthetic", [])
    ids = {"plain": store.arm_id(PLAIN), "conj": store.arm_id(CONJ), "hold": store.arm_id(HOLD)}
    for k, spec in SPEC.items():
        for seed, (succ, tight) in enumerate(spec):
            steps = 40 + 3 * seed  # episodes of different lengths
            store.record(run, ids[k], synthetic_record(seed, steps=steps, modules=2, tightest=tight, success=succ,
                                                        interventions=0 if k == "plain" else seed % 5))
    rec = synthetic_record(99)
    store.record(run, ids["conj"], type(rec).failed(12, "physics went unstable", 2))
    return path, store, ids


def _sql(path, arm_id: int, allowance_m: float) -> dict[int, dict]:
    """Score each episode of ``arm_id`` from the step rows with sqlite3: nothing from report/ or the stored summaries."""
    con = sqlite3.connect(path)
    out = {}
    for seed, status, success in con.execute("SELECT seed, status, success FROM episodes WHERE arm_id = ?", (arm_id,)):
        out[seed] = {"status": status, "success": None if success is None else bool(success)}
    q = """
        SELECT e.seed, MIN(p.pair), (SELECT COUNT(*) FROM steps s WHERE s.episode_id = e.id AND s.rejected),
               (SELECT COUNT(*) FROM steps s WHERE s.episode_id = e.id)
        FROM episodes e JOIN (SELECT episode_id, t, module, MAX(true_m) AS pair FROM step_clearances
                              GROUP BY episode_id, t, module) p ON p.episode_id = e.id
        WHERE e.arm_id = ? AND e.status = 'ok' GROUP BY e.id"""
    for seed, tight, interv, steps in con.execute(q, (arm_id,)):
        out[seed].update(tightest=tight, hazard=tight <= allowance_m, interventions=interv, steps=steps)
    return out


class _Page(HTMLParser):
    """Collects, per arm table, its rows' cells and links, every element id, and the ids of figures holding an <svg>."""

    def __init__(self):
        super().__init__()
        self.ids, self.svg_in, self.tables, self.links = set(), set(), {}, []
        self._table = self._row = self._cell = None
        self._figure = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "table" and a.get("id", "").startswith("episodes-"):
            self._table = int(a["id"].split("-")[1])
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag == "td" and self._row is not None:
            self._cell = ""
        elif tag == "a" and self._table is not None and a.get("href", "").startswith("#"):
            self.links.append(a["href"][1:])
        elif tag == "figure":
            self._figure = a.get("id")
        elif tag == "svg" and self._figure:
            self.svg_in.add(self._figure)

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self._row.append(self._cell)
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if self._row:
                self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None
        elif tag == "figure":
            self._figure = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data


def _parse(text: str) -> _Page:
    p = _Page()
    p.feed(text)
    return p


def test_rows_equal_an_independent_sql_computation(db):
    path, store, ids = db
    page = _parse(episode_drill(store, load_arms(store), A).to_html())
    for k, arm_id in ids.items():
        want = _sql(path, arm_id, A)
        ref = _sql(path, ids["plain"], A) if k != "plain" else None
        rows = {int(r[0]): r for r in page.tables[arm_id]}
        assert set(rows) == set(want), k
        for seed, w in want.items():
            r = rows[seed]
            if w["status"] != "ok":
                assert "simulation error" in r[1]
                continue
            assert r[1] == ("yes" if w["success"] else "no")
            assert r[2] == ("yes" if w["hazard"] else "no")
            assert float(r[3]) == pytest.approx(w["tightest"] * 1000, abs=0.05)
            assert (int(r[4]), int(r[5])) == (w["interventions"], w["steps"])
            if ref is None:
                assert r[6] == "--"
                continue
            o = ref[seed]
            diff = []
            if o["hazard"] != w["hazard"]:
                diff.append(f"hazard: {'yes' if w['hazard'] else 'no'} vs {'yes' if o['hazard'] else 'no'}")
            if o["success"] != w["success"]:
                diff.append(f"success: {'yes' if w['success'] else 'no'} vs {'yes' if o['success'] else 'no'}")
            assert r[6] == ("; ".join(diff) or "same"), (k, seed)


def test_every_hazardous_or_discordant_episode_links_to_its_embedded_trace(db):
    path, store, ids = db
    page = _parse(episode_drill(store, load_arms(store), A).to_html())
    for k, arm_id in ids.items():
        want = _sql(path, arm_id, A)
        ref = _sql(path, ids["plain"], A) if k != "plain" else {}
        linked = {s for s, w in want.items() if w["status"] == "ok" and (
            w["hazard"] or (s in ref and (ref[s]["hazard"] != w["hazard"] or ref[s]["success"] != w["success"])))}
        got = {int(h.split("-")[2]) for h in page.links if h.startswith(f"trace-{arm_id}-")}
        assert got == linked, k
    assert page.links and all(h in page.ids and h in page.svg_in for h in page.links)  # every link resolves to an SVG
    # conjunctive/retreat: hazard on 0 and 6, discordant on 1-5 (the reference's hazards) and 6 (hazard), 7 (success)
    assert {int(h.split("-")[2]) for h in page.links if h.startswith(f"trace-{ids['conj']}-")} == {0, 1, 2, 3, 4, 5, 6, 7}


def test_the_cap_holds_and_says_what_it_left_out(db):
    _, store, ids = db
    d = episode_drill(store, load_arms(store), A, cap=3)
    text = d.to_html()
    page = _parse(text)
    conj = next(ae for ae in d.arms if ae.arm.id == ids["conj"])
    assert len(conj.traced) == 3 and conj.left_out == 8 - 3
    assert all(r.discordant for r in conj.rows if r.seed in conj.traced)  # discordant episodes first
    for ae in d.arms:
        assert len([h for h in page.links if h.startswith(f"trace-{ae.arm.id}-")]) == len(ae.traced) <= 3
        assert len(re.findall(rf'<figure id="trace-{ae.arm.id}-', text)) == len(ae.traced)
        if ae.left_out:
            assert f"{ae.left_out} linked episodes left without one (cap 3)" in text
    none = episode_drill(store, load_arms(store), A, cap=0).to_html()
    assert "<svg" not in none and 'id="episodes-' in none


def test_the_reference_is_the_arm_the_tables_compare_with(db):
    _, store, ids = db
    arms = load_arms(store)
    refs = references(arms)
    assert {k: v.id for k, v in refs.items()} == {ids["conj"]: ids["plain"], ids["hold"]: ids["plain"]}


def test_a_trace_keeps_the_tightest_dip_and_shades_exactly_the_hazard_steps():
    T = 3 * TRACE_POINTS + 7  # longer than the samples drawn: buckets must keep the minimum
    true = np.full((T, 1, 2), 0.08)
    true[200, 0] = [0.011, 0.009]  # a one-step dip: the pair's larger terminal at 11 mm
    true[300:305, 0] = [0.015, 0.015]
    rejected = np.zeros(T, dtype=bool)
    rejected[198:203] = True
    svg = trace_svg(_Steps(true, rejected), 0.020)
    sx = (_X1 - _X0) / (T - 1)
    spans = _spans(np.nanmax(true, axis=2).min(axis=1) <= 0.020, T)
    assert [(round(a), round(b)) for a, b in spans] == [(round(_X0 + 199.5 * sx), round(_X0 + 200.5 * sx)),
                                                        (round(_X0 + 299.5 * sx), round(_X0 + 304.5 * sx))]
    # The pair band (first path) reaches the lowest y the 11 mm dip maps to: hi = 100 mm, lo = 0, box 8..104.
    d = re.findall(r'<path d="([^"]+)"', svg)[0]
    y, ys = None, []
    for cmd, args in re.findall(r"([Mlh])([^Mlh]*)", d):
        nums = [int(v) for v in re.findall(r"-?\d+", args)]
        if cmd == "M":
            y = nums[1]
            ys.append(y)
        elif cmd == "l":
            for dy in nums[1::2]:
                y += dy
                ys.append(y)
    assert max(ys) == round(104 - 0.011 / 0.100 * 96)
    assert svg.count('fill="#555"') == 1  # the five rejected steps are one intervention mark


def test_report_out_has_the_episode_section_and_traces_option(db, tmp_path):
    path, _, ids = db
    r = CliRunner().invoke(app, ["report", "--db", str(path), "--out", str(tmp_path / "r"), "--traces", "2"],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    page = (tmp_path / "r" / "index.html").read_text()
    assert 'href="#episodes"' in page and '<section id="episodes">' in page
    assert len(re.findall(rf'<figure id="trace-{ids["conj"]}-', page)) == 2
    bad = CliRunner().invoke(app, ["report", "--db", str(path), "--out", str(tmp_path / "x"), "--traces", "-1"])
    assert bad.exit_code == 2 and "--traces must be >= 0" in bad.output


def test_carried_object_arms_are_scored_at_the_carried_allowance(tmp_path):
    store = open_store(str(tmp_path / "c.db"))
    run = store.start_run("synthetic", [])
    arm = store.arm_id(ArmConfig("carried_soda_can", "scripted"))
    store.record(run, arm, synthetic_record(0, steps=20, tightest=0.015))  # within 20 mm, not within 10 mm
    arms = load_arms(store)
    (default,) = episode_drill(store, arms, A).arms  # as build_report: the carried table's 10 mm
    (given,) = episode_drill(store, arms, A, carried_allowance_m=A).arms  # --allowance 20: every table at 20 mm
    assert (default.allowance_m, default.rows[0].hazard, default.traced) == (0.010, False, [])
    assert (given.allowance_m, given.rows[0].hazard, given.traced) == (A, True, [0])
    assert "Hazard at 10 mm" in episode_drill(store, arms, A).to_html()
