"""`twoterm workcells show --png`: a zoomed inset per module with the gap and the yaw, every mark in the legend,
no text over text (matplotlib's measured extents), the canvas used."""

import pytest

from twoterm_cli.results.report.layout import text_overlaps
from twoterm_cli.workcells.spec import load
from twoterm_cli.workcells.topview import topview_figure, write_topview


def _close(fig):
    import matplotlib.pyplot as plt

    plt.close(fig)


@pytest.mark.parametrize("name", ["frontier_bench", "multi_module", "fixed_bench_50", "libero_frontier_bench"])
def test_top_view_has_an_inset_per_module_and_no_overlapping_text(name):
    spec = load(name)
    fig = topview_figure(spec, (18.0, 34.1))
    try:
        main, *insets, legend_ax = fig.axes
        assert len(insets) == len(spec.modules)
        assert text_overlaps(fig) == []
        for iax, m in zip(insets, spec.modules):
            texts = [t.get_text() for t in iax.texts]
            assert f"yaw {m.yaw_deg:g}°" in texts and any(t.startswith("2s = ") for t in texts)
            # Zoomed: the inset shows a few centimetres around the module, centred on it.
            (x0, x1), (y0, y1) = iax.get_xlim(), iax.get_ylim()
            assert x1 - x0 < 250 and x0 < m.center_m[0] * 1000 < x1 and y0 < m.center_m[1] * 1000 < y1
        # Every kind of mark is named in the legend.
        labels = [t.get_text() for t in legend_ax.get_legend().get_texts()]
        for what in ("robot base", "arm's reach", "route", "pick", "place zone", "module case", "terminal 0 busbar",
                     "terminal 1 busbar", "zoomed at the right", "bench x axis", "module yaw", "2s: gap"):
            assert any(what in t for t in labels), what
        if spec.libero is not None:
            assert any("other scene object" in t for t in labels) and any(t.startswith("payload: ") for t in labels)
    finally:
        _close(fig)


def test_top_view_uses_the_canvas(tmp_path):
    # The bench stops at the arm's reach and the insets and legend fill the right: no empty third of the canvas.
    spec = load("frontier_bench")
    fig = topview_figure(spec)
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        W = fig.bbox.width
        boxes = [ax.get_tightbbox(r) for ax in fig.axes]
        left, right = min(b.x0 for b in boxes), max(b.x1 for b in boxes)
        assert left < W / 6 and right > W * 5 / 6
        # Columns: whatever third of the width, something is drawn in it.
        for k in range(3):
            lo, hi = W * k / 3, W * (k + 1) / 3
            assert any(b.x0 < hi and b.x1 > lo for b in boxes), k
        assert fig.axes[0].get_xlim()[1] < 500  # the bench cut past the arm's reach (x 240 mm on this bench)
    finally:
        _close(fig)
    png = write_topview(spec, tmp_path / "top.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert write_topview(spec, tmp_path / "again.png").read_bytes() == png.read_bytes()  # the same bytes each time
