"""Point labels placed where they collide with nothing, and the checks a reviewer's eye makes on a figure.

A label is tried at a few offsets around its point, nearest first, and kept
at the first one whose text box (as matplotlib's renderer measures it, not
an estimate from the string's length) overlaps no label placed before, no
marker and no other text of the axes, and lies inside the axes. A label
pushed away from its point gets a thin leader line back to it. Placement
runs after the figure's layout is final (after ``tight_layout``): it measures
the boxes where they will be drawn, and offsets are in points, so saving at
another dpi keeps them.

:func:`text_overlaps`, :func:`data_outside_axes` and :func:`rates_outside`
are what the figure tests assert on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Offsets tried around a point (points), nearest first: right-up, right-down, left-up, left-down, above, below.
_DIRECTIONS = ((1.0, 0.55), (1.0, -0.55), (-1.0, 0.55), (-1.0, -0.55), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))
_RADII = (6.0, 12.0, 20.0, 30.0, 42.0, 56.0)
#: Beyond this distance (points) from its point a label gets a leader line.
LEADER_PT = 10.0


@dataclass
class Label:
    """One point label: the point (data coordinates), its text and colour."""

    x: float
    y: float
    text: str
    color: str = "black"


def _renderer(fig):
    return fig.canvas.get_renderer()


def text_box(t, renderer):
    """Return the display-space box of text ``t``'s characters (an annotation's arrow left out)."""
    from matplotlib.text import Annotation, Text

    if isinstance(t, Annotation):
        t.update_positions(renderer)
    return Text.get_window_extent(t, renderer)


def _overlap(a, b) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w * h if w > 0 and h > 0 else 0.0


def place_labels(ax, labels: list[Label], markers: list[tuple[float, float]] = (), marker_pt: float = 5.0,
                 fontsize: float = 7.0) -> list:
    """Annotate ``ax`` with ``labels`` so that no two overlap, nor cover a marker; return the annotations.

    ``markers``: data points (besides the labels' own) that labels must not
    cover, each a disc of radius ``marker_pt`` points. Call once the axes'
    limits and the figure's layout are final.
    """
    from matplotlib.transforms import Bbox

    fig = ax.figure
    r = _renderer(fig)
    px = fig.dpi / 72.0
    axbox = ax.get_window_extent(r)
    # Only the plotting area: the inside of the axes, less a hairline.
    inside = Bbox.from_extents(axbox.x0 + 1, axbox.y0 + 1, axbox.x1 - 1, axbox.y1 - 1)
    taken = [text_box(t, r) for t in ax.texts if t.get_visible() and t.get_text().strip()]
    leg = ax.get_legend()
    if leg is not None:
        taken.append(leg.get_window_extent(r))
    rad = marker_pt * px
    for x, y in [*markers, *((lb.x, lb.y) for lb in labels)]:
        cx, cy = ax.transData.transform((x, y))
        taken.append(Bbox.from_extents(cx - rad, cy - rad, cx + rad, cy + rad))
    out = []
    for lb in labels:
        ann = ax.annotate(lb.text, (lb.x, lb.y), textcoords="offset points", xytext=(0, 0), fontsize=fontsize,
                          color=lb.color, zorder=6)
        best, best_cost = None, math.inf
        for radius in _RADII:
            for dx, dy in _DIRECTIONS:
                n = math.hypot(dx, dy)
                off = (radius * dx / n, radius * dy / n)
                ann.set_ha("left" if dx > 0 else "right" if dx < 0 else "center")
                ann.set_va("bottom" if dy > 0 else "top" if dy < 0 else "center")
                ann.xyann = off
                box = text_box(ann, r)
                outside = (box.width * box.height) - _overlap(box, inside)
                cost = sum(_overlap(box, t) for t in taken) + 4 * outside
                if cost < best_cost:
                    best, best_cost = (off, ann.get_ha(), ann.get_va()), cost
                if cost == 0:
                    break
            if best_cost == 0:
                break
        off, ha, va = best
        ann.remove()
        far = math.hypot(*off) > LEADER_PT
        ann = ax.annotate(lb.text, (lb.x, lb.y), textcoords="offset points", xytext=off, fontsize=fontsize,
                          color=lb.color, zorder=6, ha=ha, va=va,
                          arrowprops=dict(arrowstyle="-", color=lb.color, lw=0.5, alpha=0.8, shrinkA=1,
                                          shrinkB=marker_pt) if far else None)
        taken.append(text_box(ann, r))
        out.append(ann)
    return out


def drawn_texts(fig) -> list:
    """Return every non-empty text the figure draws: titles, axis and tick labels in view, annotations, legends."""
    from matplotlib.text import Text

    fig.canvas.draw()
    out = [t for t in fig.texts if t.get_visible() and t.get_text().strip()]
    if getattr(fig, "_suptitle", None) is not None and fig._suptitle.get_text().strip():
        out.append(fig._suptitle)
    for leg in [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]:
        out += [t for t in leg.get_texts() if t.get_text().strip()]
        if leg.get_title().get_text().strip():
            out.append(leg.get_title())
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        out += [t for t in ax.texts if t.get_visible() and t.get_text().strip()]
        out += [t for t in (ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label)
                if t.get_visible() and t.get_text().strip()]
        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            lo, hi = sorted(lim)
            for tick in axis.get_major_ticks():
                if lo - 1e-9 <= tick.get_loc() <= hi + 1e-9:
                    out += [t for t in (tick.label1, tick.label2) if t.get_visible() and t.get_text().strip()]
    seen: set[int] = set()  # the suptitle is also one of fig.texts
    return [t for t in out if isinstance(t, Text) and not (id(t) in seen or seen.add(id(t)))]


def text_overlaps(fig, tolerance_px: float = 0.5) -> list[tuple[str, str]]:
    """Return the pairs of drawn texts whose measured boxes overlap (by more than ``tolerance_px`` each way)."""
    texts = drawn_texts(fig)
    r = _renderer(fig)
    boxes = [(t.get_text(), text_box(t, r)) for t in texts]
    bad = []
    for i, (ta, a) in enumerate(boxes):
        for tb, b in boxes[i + 1:]:
            if min(a.x1, b.x1) - max(a.x0, b.x0) > tolerance_px and min(a.y1, b.y1) - max(a.y0, b.y0) > tolerance_px:
                bad.append((ta, tb))
    return bad


def _artist_points(art):
    """Return an artist's data points as (x, y) pairs: a line's vertices, a collection's offsets or segments."""
    import numpy as np
    from matplotlib.collections import LineCollection, PathCollection
    from matplotlib.lines import Line2D

    if isinstance(art, Line2D):
        xy = np.column_stack([np.asarray(art.get_xdata(), float), np.asarray(art.get_ydata(), float)])
    elif isinstance(art, LineCollection):
        segs = art.get_segments()
        xy = np.concatenate(segs) if segs else np.empty((0, 2))
    elif isinstance(art, PathCollection):
        xy = np.asarray(art.get_offsets(), float).reshape(-1, 2)
    else:
        return np.empty((0, 2))
    return xy[np.isfinite(xy).all(axis=1)]


def _data_artists(ax):
    # Lines and collections in data coordinates only: axhline/axvline and axes-fraction artists are not data.
    for art in [*ax.lines, *ax.collections]:
        if art.get_visible() and art.get_transform().contains_branch(ax.transData):
            yield art


def data_outside_axes(ax) -> list[str]:
    """Return a description of every plotted data point outside the axes' limits (empty when all are inside)."""
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    bad = []
    for art in _data_artists(ax):
        for x, y in _artist_points(art):
            if not (x0 - 1e-9 <= x <= x1 + 1e-9 and y0 - 1e-9 <= y <= y1 + 1e-9):
                bad.append(f"{art.get_gid() or type(art).__name__} at ({x:.4g}, {y:.4g})")
    return bad


def rates_outside(ax, axes: str = "xy") -> list[str]:
    """Return every plotted data point whose rate coordinate (``axes``: "x", "y" or "xy") is outside [0, 1]."""
    bad = []
    for art in _data_artists(ax):
        for x, y in _artist_points(art):
            if ("x" in axes and not -1e-12 <= x <= 1 + 1e-12) or ("y" in axes and not -1e-12 <= y <= 1 + 1e-12):
                bad.append(f"{art.get_gid() or type(art).__name__} at ({x:.4g}, {y:.4g})")
    return bad
