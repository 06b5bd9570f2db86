"""What a reviewer checks on a figure, measured by matplotlib itself: labels clear of each other, data inside the axes,
rates inside [0, 1], the interval named in the figure, human titles, the paper's fallback order, column-sized strips,
no figure that only repeats another."""

import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.results.report import build_report, load_arms
from twoterm_cli.results.report.figure import (COLUMN_IN, INTERVAL_NOTE, clearance_figure, composite_sweep_figure, fallback_figure,
                                       frontier_arms, frontier_figure, frontier_series)
from twoterm_cli.results.report.layout import Label, data_outside_axes, place_labels, rates_outside, text_box, text_overlaps

from _figure_db import N, WC, checked_save, figure_db
from _synthetic import synthetic_record


@pytest.fixture
def arms(tmp_path):
    return load_arms(figure_db(tmp_path / "fig.db"))


def _legend_texts(leg):
    return [t.get_text() for t in leg.get_texts()]


def test_frontier_figure_draws_every_point_at_its_rates_and_labels_clear_of_each_other(arms):
    fig = frontier_figure({f"{WC} (scripted)": frontier_arms(arms)}, 0.020)
    ax = fig.axes[0]
    assert text_overlaps(fig) == []
    assert data_outside_axes(ax) == [] and rates_outside(ax) == []
    # No offset: every drawn marker sits exactly on a point of the series (the unfiltered star under conjunctive 5 mm).
    pts = {(round(p["x"], 9), round(p["y"], 9)) for s in frontier_series(arms, 0.020).values() for p in s}
    drawn = {(round(float(line.get_xdata()[0]), 9), round(float(line.get_ydata()[0]), 9))
             for line in ax.get_lines() if len(line.get_xdata()) == 1 and line.get_markersize() > 0
             and line.get_marker() not in ("|", "_")}  # error-bar caps are the bars' ends, not points
    assert drawn == pts
    assert all(line.get_transform() == ax.transData for line in ax.get_lines())
    # Coincident points of one series share a label; the coincidence and the interval are said in the figure.
    texts = [t.get_text() for t in ax.texts]
    assert "20/5, 20/10 mm" in texts and "5 mm" in texts and "10 mm" in texts
    legend = _legend_texts(ax.get_legend())
    assert INTERVAL_NOTE in legend and "95% Wilson score" in INTERVAL_NOTE
    assert any(t.startswith("points at equal rates (2 places)") for t in legend)
    # Human title: the workcell's description and the policy's label, not the ids.
    title = ax.get_title()
    assert "50 mm pair raised to the payload's transport height" in title and "scripted policy" in title
    assert "frontier_bench" not in title and "(scripted)" not in title


def test_frontier_labels_stay_clear_at_low_n_and_without_error_bars(tmp_path):
    # Ten labelled points within a few hundredths: the placement must still find room for each.
    spec = {("none", None, None, None): (9, 3)}
    for i, m in enumerate((0.004, 0.005, 0.006, 0.007, 0.008, 0.009, 0.011, 0.012, 0.013, 0.014)):
        spec[("conjunctive", m, None, "retreat")] = (9 - i % 2, 3 - i % 3)
    arms = load_arms(figure_db(tmp_path / "crowd.db", spec, n=12))
    fig = frontier_figure({"crowd": frontier_arms(arms)}, 0.020, error_bars=False)
    ax = fig.axes[0]
    assert text_overlaps(fig) == []
    assert data_outside_axes(ax) == [] and rates_outside(ax) == []
    assert INTERVAL_NOTE not in _legend_texts(ax.get_legend())  # no bars drawn, none named


def test_place_labels_measures_the_text_and_keeps_it_inside_the_axes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(3, 2))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    xy = [(0.5 + 0.01 * i, 0.5) for i in range(6)] + [(0.99, 0.99), (0.01, 0.01)]
    anns = place_labels(ax, [Label(x, y, f"label {i} mm") for i, (x, y) in enumerate(xy)])
    r = fig.canvas.get_renderer()
    boxes = [text_box(a, r) for a in anns]
    inside = ax.get_window_extent(r)
    assert all(inside.x0 <= b.x0 and b.x1 <= inside.x1 and inside.y0 <= b.y0 and b.y1 <= inside.y1 for b in boxes)
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    # A label pushed away from its point is tied to it by a leader line.
    assert any(a.arrow_patch is not None for a in anns)
    plt.close(fig)


def test_text_overlaps_sees_an_overlap():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.text(0.5, 0.5, "10 mm")
    ax.text(0.51, 0.5, "5 mm")
    assert text_overlaps(fig) == [("10 mm", "5 mm")]
    ax.plot([0.5, 1.2], [0.5, 0.5])
    ax.set_xlim(0, 1)
    assert data_outside_axes(ax) and not rates_outside(ax, "y")
    plt.close(fig)


def test_fallback_figure_follows_the_papers_order(arms):
    fb_arms = [a for a in arms if a.config.predicate in ("none", "composite") and a.config.floor_m in (None, 0.005)]
    fig = fallback_figure("Fallback strategies", fb_arms, 0.020)
    legend = _legend_texts(fig.legends[0])
    names = [t.split(" (n = ")[0] for t in legend]
    assert names == ["hold", "retreat", "barrier projection", "sampled search", "No filter", INTERVAL_NOTE]
    # Left to right within the operating point, the same order.
    for ax, what in zip(fig.axes, ("success", "hazard")):
        xs = {line.get_gid().split(":")[1]: float(line.get_xdata()[0]) for line in ax.get_lines()
              if (line.get_gid() or "").startswith(what + ":") and line.get_gid() != f"{what}:none"}
        assert sorted(xs, key=xs.get) == ["hold", "retreat", "barrier_projection", "sampled_search"]
        assert data_outside_axes(ax) == [] and rates_outside(ax, "y") == []
    assert text_overlaps(fig) == []
    assert "frontier bench: 50 mm pair" in fig._suptitle.get_text() and "scripted policy" in fig._suptitle.get_text()


def test_clearance_strips_are_a_column_wide(arms, tmp_path):
    from PIL import Image

    from twoterm_cli.results.report.figure import save

    fa = frontier_arms(arms)
    fig = clearance_figure("Tightest simultaneous clearance", fa, 0.020)
    assert fig.get_size_inches()[0] == pytest.approx(COLUMN_IN)
    ax = fig.axes[0]
    assert text_overlaps(fig) == [] and data_outside_axes(ax) == []
    # The shared fallback and n are said once, in the title, not on every row.
    rows = [t.get_text() for t in ax.get_yticklabels()]
    assert rows[0] == "No filter" and "Conjunctive 5 mm" in rows and not any("retreat" in r or "n =" in r for r in rows)
    assert "retreat fallback" in ax.get_title() and f"n = {N} each" in ax.get_title()
    png, = save(fig, tmp_path / "clearance", pdf=False)
    w, h = Image.open(png).size
    assert w <= (COLUMN_IN + 0.2) * 160 and h < 1.6 * w  # 160 dpi, 0.1 in padding a side: a column, not 1265 px


def test_composite_sweep_labels_are_joined_and_clear(arms):
    sweep = [a for a in arms if not a.config.filtered or
             (a.config.predicate == "composite" and a.config.fallback == "retreat")]
    fig = composite_sweep_figure("Composite sweep", sweep, 0.020)
    ax = fig.axes[0]
    assert "20/5, 20/10" in [t.get_text() for t in ax.texts]
    assert text_overlaps(fig) == [] and data_outside_axes(ax) == [] and rates_outside(ax) == []


def test_every_report_figure_passes_the_checks_and_none_repeats_another(tmp_path, monkeypatch):
    from twoterm_cli.results.report.files import write_report

    store = figure_db(tmp_path / "fig.db")
    # A contact-monitor arm (the off-frontier dot chart) and a sensing-error arm (the noise figure).
    run = store.start_run("more", [])
    for cfg in (ArmConfig(WC, "scripted", "contact", None, None, "retreat"),
                ArmConfig(WC, "scripted", "conjunctive", 0.02, None, "retreat", noise_kind="terminal", noise_sigma_m=0.005)):
        arm = store.arm_id(cfg)
        for seed in range(N):
            store.record(run, arm, synthetic_record(seed, steps=12, tightest=0.012 if seed < 6 else 0.04,
                                                    success=seed < 30, interventions=1))
    arms = load_arms(store)
    seen: list[str] = []
    checked_save(monkeypatch, seen)
    written = {p.name for p in write_report(tmp_path / "rep", build_report(arms, 0.02), arms, 0.02)}
    assert {"frontier_figure_frontier_bench_scripted", "clearance_frontier_bench_scripted",
            "fallback_figure_frontier_bench_scripted", "noise_figure_frontier_bench_scripted",
            "arms_figure_frontier_bench_scripted"} <= set(seen)
    # One workcell and policy: frontier.png would be frontier_figure_* again, clearance_reach the first row of
    # clearance_*; neither is written.
    assert "frontier.png" not in written and "clearance_reach.png" not in written


def test_a_second_workcell_brings_back_the_combined_figures(tmp_path, monkeypatch):
    from twoterm_cli.results.report.files import write_report

    store = figure_db(tmp_path / "fig.db")
    run = store.start_run("more", [])
    for cfg in (ArmConfig("narrow_pair", "scripted"), ArmConfig("narrow_pair", "scripted", "conjunctive", 0.02, None, "retreat")):
        arm = store.arm_id(cfg)
        for seed in range(N):
            store.record(run, arm, synthetic_record(seed, steps=12, tightest=0.03, success=seed < 30,
                                                    interventions=1 if cfg.filtered else 0))
    arms = load_arms(store)
    seen: list[str] = []
    checked_save(monkeypatch, seen)
    written = {p.name for p in write_report(tmp_path / "rep", build_report(arms, 0.02), arms, 0.02)}
    assert {"frontier.png", "frontier.pdf", "clearance_reach.png"} <= written
    assert "clearance_reach" in seen


def test_occupancy_figure_draws_each_predicates_share_inside_its_axes():
    from twoterm_cli.filter.registry import occupancy_predicates
    from twoterm_cli.results.report.data import ArmData, EpisodeSummary
    from twoterm_cli.results.report.figure import occupancy_figure

    preds = occupancy_predicates()
    margins = (0.02, 0.04)
    ep = EpisodeSummary(True, 0.05, 50, 0)  # 50 steps an episode
    # Two benches of 4 episodes (400 steps pooled); predicate i is active on 10 i + 5 k steps per bench at margin k.
    arms = [ArmData(b, ArmConfig(w, "scripted"), {s: ep for s in range(4)},
                    activations={(p, m): 10 * i + 5 * k for i, p in enumerate(preds) for k, m in enumerate(margins)})
            for b, w in ((1, "fixed_bench_72"), (2, "fixed_bench_38"))]
    fig = occupancy_figure(arms)
    ax = fig.axes[0]
    assert text_overlaps(fig) == [] and data_outside_axes(ax) == []
    lines = {line.get_gid(): line for line in ax.get_lines() if line.get_gid()}
    assert set(lines) == set(preds)
    for i, p in enumerate(preds):
        assert list(lines[p].get_xdata()) == [20.0, 40.0]
        assert list(lines[p].get_ydata()) == pytest.approx([100 * 2 * (10 * i + 5 * k) / 400 for k in range(2)])
    assert "(n = 8 episodes, 400 steps)" in ax.get_title() and ax.get_ylim()[0] == 0
