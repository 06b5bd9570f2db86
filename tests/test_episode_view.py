"""`twoterm episode`: one stored episode's summary and clearance plot, and the docs' SQL for its first intervention."""

import json
import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.results.episode_view import load_trace, summary
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "e.db"
    store = open_store(str(path))
    run = store.start_run("synthetic", [])
    plain = store.arm_id(ArmConfig("w", "scripted"))
    filt = store.arm_id(ArmConfig("w", "scripted", "conjunctive", 0.03, None, "retreat"))
    store.record(run, plain, synthetic_record(0, steps=40, tightest=0.012))
    rec = synthetic_record(0, steps=40, tightest=0.012)
    rec.rejected[:] = False
    rec.rejected[[7, 9, 30]] = True
    rec.fallback[:] = None
    rec.fallback[[7, 9]] = "retreat"
    rec.fallback[30] = "hold"
    rec.true_clearance[7, 0] = [0.031, 0.029]
    rec.seen_clearance[7, 0] = [0.032, 0.030]
    store.record(run, filt, rec)
    return path, plain, filt


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


def test_summary_first_intervention_and_tightest(db):
    path, _, filt = db
    tr = load_trace(open_store(str(path), readonly=True), filt, 0)
    s = summary(tr, 0.020)
    assert s["steps"] == 40 and s["interventions"] == 3 and s["fallbacks"] == {"hold": 1, "retreat": 2}
    f = s["first_intervention"]
    assert f["step"] == 7 and f["fallback"] == "retreat" and f["true_mm"] == [[31.0, 29.0]]
    assert f["seen_mm"] == [[32.0, 30.0]]  # synthetic seen = true + 1 mm
    # synthetic_record puts the tightest pair (12, 11 mm) at step 20: the pair's larger one counts.
    assert s["tightest_mm"] == 12.0 and s["tightest_at"]["step"] == 20 and s["hazard"] and s["first_hazard_step"] == 20
    assert not summary(tr, 0.011)["hazard"]
    assert s["tightest_mm"] == pytest.approx(tr.pair_m.min() * 1000)


def test_episode_command_summary_plot_and_compare(db, tmp_path):
    path, plain, filt = db
    png = tmp_path / "trace.png"
    code, out = _cli("episode", "--db", path, "--arm", filt, "--seed", 0, "--plot", png, "--compare", plain)
    assert code == 0, out
    assert "step 7, fallback retreat" in out and "3 of 40 steps" in out and "hazard at 20 mm" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    code, out = _cli("episode", "--db", path, "--arm", filt, "--seed", 0, "--json")
    assert code == 0 and json.loads(out)["first_intervention"]["step"] == 7
    code, out = _cli("episode", "--db", path, "--arm", 9, "--seed", 0)
    assert code == 2 and "no arm 9" in out
    code, out = _cli("episode", "--db", path, "--arm", filt, "--seed", 5)
    assert code == 2 and "no episode at seed 5" in out and "seeds 0..0" in out


def test_schema_doc_first_intervention_query(db):
    path, _, filt = db
    text = (DOCS / "schema.md").read_text()
    block = next(b for b in re.findall(r"```sql\n(.*?)```", text, re.S) if "MIN(t) FROM steps" in b)
    rows = sqlite3.connect(path).execute(block.replace("arm_id = 2", f"arm_id = {filt}")).fetchall()
    assert [(t, fb, m, j) for t, fb, m, j, *_ in rows] == [(7, "retreat", 0, 0), (7, "retreat", 0, 1)]
    assert np.allclose([r[4] for r in rows], [31.0, 29.0]) and np.allclose([r[5] for r in rows], [32.0, 30.0])


def _figure(db, allowance_m=0.020):
    from twoterm_cli.results.episode_view import trace_figure

    path, plain, filt = db
    store = open_store(str(path), readonly=True)
    fig = trace_figure([load_trace(store, filt, 0), load_trace(store, plain, 0)], allowance_m)
    fig.canvas.draw()
    return fig


def _texts(fig):
    """Return (what, window extent) of every visible, non-empty text box, a legend as one box."""
    r = fig.canvas.get_renderer()
    out = [("suptitle", fig._suptitle.get_window_extent(r))]
    for i, ax in enumerate(fig.axes):
        for what, t in (("ylabel", ax.yaxis.label), ("xlabel", ax.xaxis.label), ("title", ax.title)):
            if t.get_visible() and t.get_text():
                out.append((f"axes {i} {what}", t.get_window_extent(r)))
        for t in ax.get_xticklabels() + ax.get_yticklabels():
            if t.get_visible() and t.get_text():
                out.append((f"axes {i} tick {t.get_text()}", t.get_window_extent(r)))
    for leg in fig.legends:
        out.append(("legend", leg.get_window_extent(r)))
    return out


def test_plot_interventions_have_their_own_axis_and_hazard_steps_are_shaded(db):
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from twoterm_cli.results.episode_view import hazard_intervals

    fig = _figure(db)
    try:
        clearance, interventions = fig.axes
        # Every value drawn lies inside its axes.
        for ax in fig.axes:
            (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
            for ln in ax.get_lines():
                x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
                if ln.get_linestyle() != "None" and len(x) == 2 and x[0] == 0 and x[1] == 1:
                    continue  # axhline: axes coordinates in x
                assert ((y0 <= y) & (y <= y1)).all() and ((x0 <= x) & (x <= x1)).all(), ln.get_label()
        # The clearance axis holds curves only; the intervention marks are on their own axis, row 0 the filtered arm.
        assert all(ln.get_marker() in ("None", None, "") for ln in clearance.get_lines())
        marks = [ln for ln in interventions.get_lines() if ln.get_label().startswith("intervention")]
        assert sorted(int(x) for ln in marks for x in ln.get_xdata()) == [7, 9, 30]
        assert {ln.get_label() for ln in marks} == {"intervention: retreat", "intervention: hold"}
        assert all(set(ln.get_ydata()) == {0} for ln in marks)
        assert [t.get_text() for t in interventions.get_yticklabels()] == ["arm 2", "arm 1 (no filter)"]
        # The hazard steps (the tightest pair, 12 mm at step 20, within 20 mm) are shaded, one band per arm.
        spans = [p for p in clearance.patches if p.get_label().startswith("hazard")]
        assert len(spans) == 2
        for p in spans:
            xs = p.get_path().vertices[:, 0] if not hasattr(p, "get_x") else [p.get_x(), p.get_x() + p.get_width()]
            assert min(xs) == pytest.approx(19.5) and max(xs) == pytest.approx(20.5)
        # Terminal names as in the tables, never d1/d2.
        labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
        assert "terminal 0 (true) [arm 2]" in labels and "terminal 1 (true) [arm 1]" in labels
        everything = labels + [t.get_text() for ax in fig.axes for t in (ax.yaxis.label, ax.xaxis.label)]
        assert not any(re.search(r"\bd[12]\b", t) for t in everything + [fig._suptitle.get_text()])
        # No two text boxes overlap (as matplotlib measures them), and the legend covers no axes.
        boxes = _texts(fig)
        for i, (a, ba) in enumerate(boxes):
            for b, bb in boxes[i + 1:]:
                assert not ba.overlaps(bb), (a, b)
        legend = next(bb for w, bb in boxes if w == "legend")
        for ax in fig.axes:
            assert not legend.overlaps(ax.get_window_extent()), "the legend covers an axes"
    finally:
        plt.close(fig)
    assert hazard_intervals(np.array([0.03, 0.01, 0.02, 0.05, 0.0]), 0.02) == [(1, 2), (4, 4)]
    assert hazard_intervals(np.array([0.03, 0.04]), 0.02) == []


def test_plot_without_hazard_shades_nothing(db):
    import matplotlib.pyplot as plt

    fig = _figure(db, allowance_m=0.005)
    try:
        assert not [p for p in fig.axes[0].patches if p.get_label().startswith("hazard")]
        assert fig.axes[0].get_ylim()[0] < 5.0 < fig.axes[0].get_ylim()[1]  # the allowance line is inside too
    finally:
        plt.close(fig)


def test_an_episode_that_failed_at_once_still_plots(tmp_path):
    import warnings

    from twoterm_cli.results.episode_view import plot_traces

    store = open_store(str(tmp_path / "f.db"))
    arm = store.arm_id(ArmConfig("w", "scripted", "conjunctive", 0.03, None, "retreat"))
    store.record(store.start_run("synthetic", []), arm, type(synthetic_record(0)).failed(0, "physics went unstable", 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no singular axis limits
        out = plot_traces([load_trace(open_store(str(tmp_path / "f.db"), readonly=True), arm, 0)], tmp_path / "f.png", 0.02)
    assert out.read_bytes()[:4] == b"\x89PNG"
