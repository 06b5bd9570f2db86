"""Figures: the safety-utility frontier, fallbacks, sensing error, occupancy, tightest clearances.

Every figure draws a series in its predicate's (or fallback's) own colour and
marker from :mod:`.styles`, the unfiltered arm as a black star; 95% Wilson
intervals in the series colour; labels with units; the legend, naming the
series and its n, outside the axes so it never covers data. An axis is never
zoomed below :data:`MIN_SPAN` of a rate, and a figure whose rate axes do not
start at 0 says so, so a 0.03 difference cannot fill a plot unannounced.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from ...filter.registry import label as kind_label
from ..stats import wilson
# frontier_arms and off_frontier_arms live in .data (the frontier table chooses its rows by them too); imported here
# for the figures and for callers that find them in this module.
from .data import ArmData, frontier_arms, noise_operating_points, off_frontier_arms, pooled_activations
from .styles import UNFILTERED, fallback_style, predicate_style
from .tables import fallback_label, mm

#: The smallest range a rate axis shows (a fraction of 1).
MIN_SPAN = 0.25
#: Points closer than this (in rate units) on both axes coincide: drawn nested, at their exact rates, labels joined.
COINCIDENT = 0.004


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _op_label(margin_m: float | None, floor_m: float | None) -> str:
    """Return "20 mm" or "20/5 mm" (margin/floor); "" without a margin."""
    if margin_m is None:
        return ""
    return (f"{mm(margin_m)}/{mm(floor_m)}" if floor_m is not None else mm(margin_m)) + " mm"


def _point_label(c) -> str:
    return _op_label(c.margin_m, c.floor_m)


def frontier_series(arms: list[ArmData], allowance_m: float) -> dict[str, list[dict]]:
    """Return {series label: [points]} for one workcell's frontier arms; each point has x=hazard, y=success, label, n.

    One series per predicate (per predicate and fallback when several
    fallbacks sweep margins); points sorted by margin; "No filter" is its own
    one-point series. Points carry their Wilson intervals, predicate,
    fallback and whether a margin refinement placed them.
    """
    arms = frontier_arms(arms)
    fbs_per_pred = defaultdict(set)
    for a in arms:
        if a.config.filtered:
            fbs_per_pred[a.config.predicate].add(a.config.fallback)
    series: dict[str, list[dict]] = defaultdict(list)
    for a in arms:
        c = a.config
        if not c.filtered:
            key, text = "No filter", "none"
        else:
            key = kind_label(c.predicate)
            if len(fbs_per_pred[c.predicate]) > 1:
                key += f" ({kind_label(c.fallback)})"
            text = _point_label(c) or "-"
        k_s = sum(e.success for e in a.episodes.values())
        k_h = sum(e.hazard(allowance_m) for e in a.episodes.values())
        series[key].append({"x": k_h / a.n, "y": k_s / a.n, "label": text, "n": a.n, "arm_id": a.id,
                            "x_ci": wilson(k_h, a.n), "y_ci": wilson(k_s, a.n), "predicate": c.predicate,
                            "fallback": c.fallback, "refined": a.refined,
                            "margin": c.margin_m or 0.0, "floor": c.floor_m if c.floor_m is not None else -1.0})
    for pts in series.values():
        pts.sort(key=lambda p: (p["margin"], p["floor"]))
    return dict(series)


def _span(lo: float, hi: float) -> tuple[float, float]:
    """Return an axis range covering [lo, hi], at least MIN_SPAN wide, inside [0, 1] (with a little padding)."""
    lo, hi = max(0.0, lo), min(1.0, hi)
    if hi - lo < MIN_SPAN:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - MIN_SPAN / 2, mid + MIN_SPAN / 2
        if lo < 0:
            lo, hi = 0.0, MIN_SPAN
        if hi > 1:
            lo, hi = 1.0 - MIN_SPAN, 1.0
    pad = 0.03 * (hi - lo)
    return lo - pad, hi + pad


def coincident_groups(points: list[tuple[float, float]]) -> list[list[int]]:
    """Return the indices of ``points`` grouped by coincidence (within COINCIDENT on both axes of a group's first)."""
    groups: list[list[int]] = []
    for i, (x, y) in enumerate(points):
        for g in groups:
            x0, y0 = points[g[0]]
            if abs(x - x0) < COINCIDENT and abs(y - y0) < COINCIDENT:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


#: The statement of the interval every rate figure draws, in the figure itself (its legend).
INTERVAL_NOTE = "bars: 95% Wilson score intervals"


def _zoom_note(xlim, ylim, xname="hazard", yname="success") -> str:
    parts = [f"{name} from {lim[0] + 0.03 * (lim[1] - lim[0]) / 1.06:.2f}" for name, lim in ((xname, xlim), (yname, ylim))
             if lim[0] > 0]
    return "axes do not start at 0: " + ", ".join(parts) if parts else ""


def _note_handles(notes) -> tuple[list, list[str]]:
    """Return invisible legend handles carrying ``notes`` as legend lines (said in the figure, outside the data)."""
    from matplotlib.lines import Line2D

    notes = [n for n in notes if n]
    return [Line2D([], [], linestyle="none", marker="none") for _ in notes], notes


def _legend(ax, notes=(), order=None) -> None:
    """Put the legend outside the axes, on the right, its series in ``order`` (a sort key of a label), then ``notes``."""
    handles, labels = ax.get_legend_handles_labels()
    if order is not None:
        pairs = sorted(zip(handles, labels), key=lambda hl: order(hl[1]))
        handles, labels = [h for h, _ in pairs], [lab for _, lab in pairs]
    nh, nl = _note_handles(notes)
    ax.legend(handles + nh, labels + nl, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
              frameon=True, handlelength=1.6)


def figure_title(what: str, arms: list[ArmData], width: int = 78) -> str:
    """Return ``what`` and, below it, the workcell's description and the policy's label: human words, not ids.

    The description is the workcell file's own (a built-in's, for arms that
    stored their workcell's content without it); a workcell without one is
    named. Wrapped at ``width`` characters.
    """
    import textwrap

    from ...policies.registry import label as policy_label
    from ...workcells.spec import WorkcellError, builtin_names, load
    from .tables import stored_spec

    if not arms:
        return what
    c = arms[0].config
    spec = stored_spec(c)
    desc = spec.description if spec is not None else ""
    if not desc and c.workcell in builtin_names():
        try:
            desc = load(c.workcell).description
        except WorkcellError:
            desc = ""
    where = f"{c.workcell.replace('_', ' ')}: {desc}" if desc else c.workcell.replace("_", " ")
    sub = textwrap.fill(f"{where}; {policy_label(c.policy)} policy", width)
    return f"{what}\n{sub}"


def _point_labels(allpts: list[dict]) -> list[tuple[float, float, str, str, list[dict]]]:
    """Return one label per coincident group of a series: (x, y, text, colour, points), texts joined ("5, 10 mm")."""
    out = []
    by_series: dict[str, list[dict]] = defaultdict(list)
    for p in allpts:
        if p["predicate"] != "none":
            by_series[p["series"]].append(p)
    for key, pts in by_series.items():
        for g in coincident_groups([(p["x"], p["y"]) for p in pts]):
            grp = [pts[i] for i in g]
            if len(grp) == 1:
                text = grp[0]["label"] + ("*" if grp[0]["refined"] else "")  # "15 mm*", as the tables mark it
            else:
                texts = [p["label"].removesuffix(" mm") + ("*" if p["refined"] else "") for p in grp]
                text = ", ".join(texts) + (" mm" if any(p["label"].endswith("mm") for p in grp) else "")
            out.append((grp[0]["x"], grp[0]["y"], text, predicate_style(grp[0]["predicate"]).color, grp))
    return out


def frontier_figure(groups: dict[str, list[ArmData]], allowance_m: float, error_bars: bool = True):
    """Return a matplotlib Figure with one frontier panel per workcell and policy.

    Every point is drawn at its exact rates (no offset): points that coincide
    are drawn nested, the later one smaller on top, and the legend says how
    many coincide; labels of one series' coincident points are joined
    ("5, 10 mm") and every label is placed clear of the others and of the
    markers (:func:`.layout.place_labels`).
    """
    from .layout import Label, place_labels

    plt = _plt()
    n = max(1, len(groups))
    fig, axes = plt.subplots(n, 1, figsize=(7.2, 4.4 * n), squeeze=False)
    titles = [figure_title("Safety-utility frontier", arms) for arms in groups.values()]
    pending = []
    for ax, (key_title, arms), title in zip(axes[:, 0], groups.items(), titles):
        if titles.count(title) > 1:  # two contents under one workcell name: the group's key tells them apart
            title += f" ({key_title})"
        series = frontier_series(arms, allowance_m)
        allpts = [dict(p, series=key) for key, pts in series.items() for p in pts]
        # Coincident points: nested markers, the first drawn largest, so each stays visible at its true rates.
        nested: dict[int, tuple[int, int]] = {}
        groups_ = coincident_groups([(p["x"], p["y"]) for p in allpts])
        for g in groups_:
            filt = [i for i in g if allpts[i]["predicate"] != "none"]
            for r, i in enumerate(filt):
                nested[i] = (r, len(filt))
        n_coincide = sum(1 for g in groups_ if len(g) > 1)
        refined_drawn = False
        for i, p in enumerate(allpts):
            key = p["series"]
            first = series[key][0]
            st = UNFILTERED if key == "No filter" else predicate_style(first["predicate"])
            pts = series[key]
            is_first = p is allpts[[q["series"] for q in allpts].index(key)]
            legend = None
            if is_first:
                n_txt = ", ".join(sorted({str(q["n"]) for q in pts}))
                legend = f"{key} (n = {n_txt})" if key == "No filter" else \
                    f"{kind_label(first['predicate'])}, {kind_label(first['fallback'])} (n = {n_txt})"
                ls = st.linestyle
                if key != "No filter" and "(" in key:
                    ls = fallback_style(first["fallback"]).linestyle
                xs, ys = [q["x"] for q in pts], [q["y"] for q in pts]
                if key != "No filter" and len(pts) > 1:
                    ax.plot(xs, ys, linestyle=ls, color=st.color, lw=1.2, alpha=0.8, zorder=2)
                # The Line2D carrying the series' gid holds its coordinates (the drawn markers are at the same ones).
                ax.plot(xs, ys, linestyle="none", marker=st.marker, color=st.color, markersize=0, gid=key, label="_" + key)
                # The legend's entry, drawn at the series' plain size (a nested point may be drawn larger).
                ax.plot([], [], linestyle="none", marker=st.marker, markersize=15 if key == "No filter" else 7,
                        color=st.color, markeredgecolor="white" if key != "No filter" else "black", markeredgewidth=0.6,
                        label=legend)
            if key == "No filter":
                # Under coincident filtered points the star grows so that its points still show around them.
                under = max((k for i2, (_, k) in nested.items()
                             if abs(allpts[i2]["x"] - p["x"]) < COINCIDENT and abs(allpts[i2]["y"] - p["y"]) < COINCIDENT),
                            default=0)
                size, z = 15 + 3.5 * under, 3
            else:
                r, k = nested.get(i, (0, 1))
                size, z = 7 + 3.5 * (k - 1 - r), 4 + r
            ax.plot([p["x"]], [p["y"]], linestyle="none", marker=st.marker, markersize=size, color=st.color,
                    markeredgecolor="white" if key != "No filter" else "black", markeredgewidth=0.6, zorder=z)
            if p["refined"]:
                ax.plot([p["x"]], [p["y"]], linestyle="none", marker="o", markersize=size + 6, markerfacecolor="none",
                        markeredgecolor=st.color, markeredgewidth=1.2, zorder=3,
                        label=None if refined_drawn else "refined margin (ring)")
                refined_drawn = True
            if error_bars:
                # max(0, .): the Wilson bound of a rate of exactly 0 or 1 can miss it by a rounding error.
                ax.errorbar([p["x"]], [p["y"]], xerr=[[max(0.0, p["x"] - p["x_ci"][0])], [max(0.0, p["x_ci"][1] - p["x"])]],
                            yerr=[[max(0.0, p["y"] - p["y_ci"][0])], [max(0.0, p["y_ci"][1] - p["y"])]], fmt="none",
                            ecolor=st.color, alpha=0.45, lw=0.9, capsize=2, zorder=1)
        if error_bars:
            los, his = [p["x_ci"][0] for p in allpts] or [0.0], [p["x_ci"][1] for p in allpts] or [1.0]
            ylo, yhi = [p["y_ci"][0] for p in allpts] or [0.0], [p["y_ci"][1] for p in allpts] or [1.0]
        else:
            los = his = [p["x"] for p in allpts] or [0.0, 1.0]
            ylo = yhi = [p["y"] for p in allpts] or [0.0, 1.0]
        xlim, ylim = _span(min(los), max(his)), _span(min(ylo), max(yhi))
        notes = [INTERVAL_NOTE if error_bars else "",
                 f"points at equal rates ({n_coincide} place{'s' if n_coincide > 1 else ''}): drawn nested" if n_coincide else ""]
        _rate_axes(ax, xlim, ylim, f"Residual hazard rate (allowance {mm(allowance_m)} mm)", title, 9, notes)
        pending.append((ax, allpts))
    fig.tight_layout()
    # Labels last: placed against the final layout, measured by the renderer.
    for ax, allpts in pending:
        labels = [Label(x, y, text, color) for x, y, text, color, _ in _point_labels(allpts)]
        place_labels(ax, labels, markers=[(p["x"], p["y"]) for p in allpts], marker_pt=5.0)
    return fig


def _rate_axes(ax, xlim, ylim, xlabel: str, title: str, fontsize: int, notes=()) -> None:
    """Finish a success-against-hazard panel: its limits (the zoom note in the legend), labels, title, grid and legend."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("Task success rate")
    ax.set_title(title, fontsize=fontsize)
    ax.grid(alpha=0.3)
    _legend(ax, [*notes, _zoom_note(xlim, ylim)])


def fixed_metadata(path: Path) -> dict:
    """Return savefig metadata that makes the file's bytes depend on the figure only (no date, no program version)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".pdf":
        return {"CreationDate": None, "Creator": None, "Producer": None}
    if suffix == ".png":
        return {"Software": None}
    return {}


def _save(fig, stem: Path, pdf: bool = True) -> list[Path]:
    plt = _plt()
    paths = [stem.with_suffix(".png")] + ([stem.with_suffix(".pdf")] if pdf else [])
    for p in paths:
        fig.savefig(p, dpi=160, bbox_inches="tight", metadata=fixed_metadata(p))
    plt.close(fig)
    return paths


def write_frontier(groups: dict[str, list[ArmData]], allowance_m: float, out_dir: Path, error_bars: bool = True) -> list[Path]:
    """Write frontier.png and frontier.pdf into ``out_dir``; return their paths."""
    return _save(frontier_figure(groups, allowance_m, error_bars), out_dir / "frontier")


# --- fallback comparison ---------------------------------------------------------------------------------------------


def _ci(k: int, n: int, r: float) -> tuple[float, float]:
    lo, hi = wilson(k, n)
    return max(0.0, r - lo), max(0.0, hi - r)


#: The paper's order of the fallbacks (its fallback table and figure); any other fallback or variant comes after.
FALLBACK_ORDER = ("hold", "retreat", "barrier_projection", "sampled_search")


def fallback_order(c) -> tuple:
    """Return the sort key of an arm's fallback: the paper's four in its order, each plain before its variants, then the rest."""
    fb = c.fallback or ""
    rank = FALLBACK_ORDER.index(fb) if fb in FALLBACK_ORDER else len(FALLBACK_ORDER)
    variant = fallback_label(c) != kind_label(fb)
    return (variant, rank, fallback_label(c))


def fallback_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return success and hazard per fallback, grouped by predicate operating point, with Wilson intervals.

    Within a group and in the legend the fallbacks follow the paper's order
    (hold, retreat, barrier projection, sampled search, then any other); the
    unfiltered arm, the dotted reference line, comes last in the legend.
    """
    plt = _plt()
    points: dict[tuple, list[ArmData]] = defaultdict(list)
    base = next((a for a in arms if not a.config.filtered), None)
    for a in arms:
        c = a.config
        if c.filtered and c.noise_kind == "none":
            points[(c.predicate, c.margin_m, c.floor_m)].append(a)
    points = {k: v for k, v in points.items() if len({a.config.fallback for a in v}) >= 2}
    keys = sorted(points, key=lambda k: (k[0], k[1] or 0, k[2] if k[2] is not None else -1))
    fig, axes = plt.subplots(1, 2, figsize=(6.4, 3.4))
    entries: dict[str, tuple] = {}
    for ax, what in zip(axes, ("success", "hazard")):
        for gi, k in enumerate(keys):
            v = sorted(points[k], key=lambda a: fallback_order(a.config))
            for j, a in enumerate(v):
                x = gi + (j - (len(v) - 1) / 2) * 0.16
                kk = sum(e.success for e in a.episodes.values()) if what == "success" else \
                    sum(e.hazard(allowance_m) for e in a.episodes.values())
                r = kk / a.n
                st = fallback_style(a.config.fallback)
                name = fallback_label(a.config)
                h = ax.errorbar([x], [r], yerr=[[_ci(kk, a.n, r)[0]], [_ci(kk, a.n, r)[1]]], fmt=st.marker, color=st.color,
                                ecolor=st.color, capsize=2, markersize=5, gid=f"{what}:{a.config.fallback}")
                h[0].set_gid(f"{what}:{a.config.fallback}")
                entries.setdefault(name, (fallback_order(a.config), h, a.n))
        if base is not None:
            r = base.success_rate() if what == "success" else base.hazard_rate(allowance_m)
            ax.axhline(r, color="black", ls=":", lw=1)
            star, = ax.plot([-0.45], [r], marker="*", color="black", markersize=11, linestyle="none", gid=f"{what}:none")
            entries.setdefault("No filter", ((True, 99, ""), star, base.n))
        ax.set_xticks(range(len(keys)))
        ax.set_xticklabels([f"{kind_label(p)}\n{_op_label(m, f)}" for p, m, f in keys], fontsize=7)
        ax.set_xlim(-0.6, len(keys) - 0.4)
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("Task success rate" if what == "success" else f"Hazard rate (allowance {mm(allowance_m)} mm)",
                      fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_title("Success", fontsize=8)
    axes[1].set_title("Hazard", fontsize=8)
    fig.suptitle(figure_title(title, arms, width=90), fontsize=9)
    ordered = sorted(entries.items(), key=lambda kv: kv[1][0])
    nh, nl = _note_handles([INTERVAL_NOTE])
    fig.tight_layout()
    fig.legend([h for _, (_, h, _) in ordered] + nh, [f"{name} (n = {n})" for name, (_, _, n) in ordered] + nl,
               fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 0.88), frameon=True, handlelength=1.6)
    return fig


# --- sensing error -----------------------------------------------------------------------------------------------------


def noise_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return hazard against the standing bias's sigma, one line per bias kind and operating point."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.2, 3.8))
    ops = noise_operating_points(arms)
    base = next((a for a in arms if not a.config.filtered), None)
    top = 0.0
    for (p, m, f, fb), v in sorted(ops.items(), key=lambda kv: str(kv[0])):
        exact = next((a for a in v if a.config.noise_kind == "none"), None)
        st = predicate_style(p)
        for kind, ls in (("terminal", "-"), ("payload", "--")):
            seq = sorted([a for a in v if a.config.noise_kind == kind], key=lambda a: a.config.noise_sigma_m)
            if not seq:
                continue
            seq = ([exact] if exact else []) + seq
            xs = [a.config.noise_sigma_m * 1000 for a in seq]
            ks = [sum(e.hazard(allowance_m) for e in a.episodes.values()) for a in seq]
            ys = [k / a.n for k, a in zip(ks, seq)]
            err = [_ci(k, a.n, y) for k, a, y in zip(ks, seq, ys)]
            top = max(top, *xs)
            n_txt = ", ".join(sorted({str(a.n) for a in seq}))
            ax.errorbar(xs, ys, yerr=[[e[0] for e in err], [e[1] for e in err]], fmt=st.marker, ls=ls, color=st.color,
                        ecolor=st.color, capsize=2, alpha=0.9, gid=f"{p}:{kind}",
                        label=f"{kind_label(p)} {_point_label(seq[-1].config)}, {kind} bias, {kind_label(fb)} (n = {n_txt})")
    if base is not None:
        ax.axhline(base.hazard_rate(allowance_m), color="black", ls=":", lw=1)
        ax.plot([0], [base.hazard_rate(allowance_m)], marker="*", color="black", markersize=12, linestyle="none",
                label=f"No filter (n = {base.n})")
    ax.set_xlim(-0.05 * max(top, 1), max(top, 1) * 1.08)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("Standing bias sigma (mm); 0: exact geometry")
    ax.set_ylabel(f"Hazard rate (allowance {mm(allowance_m)} mm)")
    ax.set_title(figure_title(title, arms), fontsize=9)
    ax.grid(alpha=0.3)
    _legend(ax, [INTERVAL_NOTE])
    fig.tight_layout()
    return fig


# --- occupancy ---------------------------------------------------------------------------------------------------------


def occupancy_figure(arms: list[ArmData]):
    """Return the activation share of each predicate evaluated offline, at each margin (pooled over the arms)."""
    from ...filter.registry import occupancy_predicates

    plt = _plt()
    steps, totals, margins = pooled_activations(arms)
    fig, ax = plt.subplots(figsize=(7.2, 3.8))
    for p in occupancy_predicates():
        if not any((p, m) in totals for m in margins):
            continue
        st = predicate_style(p)
        ys = [100 * totals.get((p, m), 0) / steps for m in margins]
        ax.plot([m * 1000 for m in margins], ys, marker=st.marker, color=st.color, ls=st.linestyle, gid=p,
                label=kind_label(p))
    n_eps = sum(a.n for a in arms if a.activations)  # the experiment's episodes, not every arm's passed in
    ax.set_xticks([m * 1000 for m in margins])
    ax.set_xticklabels([f"{mm(m)} mm" for m in margins])
    ax.set_xlabel("Margin")
    ax.set_ylabel("Active steps (% of control steps)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"Predicate activation under the unfiltered policy (n = {n_eps} episodes, {steps} steps)", fontsize=9)
    ax.grid(alpha=0.3)
    _legend(ax)
    fig.tight_layout()
    return fig


# --- tightest clearance ------------------------------------------------------------------------------------------------

#: Clearances at or above this (mm) are where the distance query stops measuring (reported as ">250").
CLEARANCE_CAP_MM = 250.0


#: A single column of a two-column paper (inches): the width of the clearance strips.
COLUMN_IN = 3.4


def clearance_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return the distribution over episodes of the tightest simultaneous clearance, one row per arm, a column wide.

    What every row shares (the fallback, n) is said once, in the title, so a
    row's label is short enough for a column-wide figure (:data:`COLUMN_IN`).
    """
    import textwrap

    import numpy as np

    plt = _plt()
    arms = [a for a in arms if a.n]
    fbs = {fallback_label(a.config) for a in arms if a.config.filtered}
    ns = {a.n for a in arms}
    one_wc = len({a.config.workcell for a in arms}) == 1
    common_fb = next(iter(fbs)) if len(fbs) == 1 else None
    fig, ax = plt.subplots(figsize=(COLUMN_IN, 1.25 + 0.2 * max(1, len(arms))))
    labels = []
    for i, a in enumerate(arms):
        vals = np.array(sorted(min(e.tightest_m * 1000, CLEARANCE_CAP_MM) for e in a.episodes.values()
                               if e.tightest_m is not None))
        st = predicate_style(a.config.predicate)
        # A deterministic vertical spread (by rank) keeps equal values visible without random jitter.
        ys = i + (np.linspace(-0.25, 0.25, len(vals)) if len(vals) > 1 else np.zeros(len(vals)))
        ax.scatter(vals, ys, s=4, color=st.color, marker=st.marker if st.marker != "*" else "o", alpha=0.6,
                   linewidths=0, gid=f"arm:{a.id}")
        if len(vals):
            ax.plot([np.median(vals)] * 2, [i - 0.35, i + 0.35], color="black", lw=1.0)
        text = _arm_text(a, workcell=not one_wc, fallback=common_fb is None)
        labels.append(text if len(ns) == 1 else f"{text} (n = {a.n})")
    ax.axvline(allowance_m * 1000, color="red", ls="--", lw=0.9)
    ax.text(allowance_m * 1000, len(arms) - 0.45, f" allowance {mm(allowance_m)} mm", color="red", fontsize=6, va="bottom")
    ax.set_yticks(range(len(arms)))
    ax.set_yticklabels(labels, fontsize=6)
    ax.set_ylim(-0.6, len(arms) - 0.1 + 0.4)
    ax.tick_params(axis="x", labelsize=6)
    ax.set_xlabel("Tightest simultaneous clearance (mm)\nmin over steps of a pair's larger terminal clearance", fontsize=6)
    shared = ", ".join(x for x in ((f"{common_fb} fallback" if common_fb else ""),
                                   (f"n = {next(iter(ns))} each" if len(ns) == 1 else ""), "black bar: median") if x)
    ax.set_title(f"{title}\n{textwrap.fill(shared, 58)}", fontsize=7)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout(pad=0.3)
    return fig


def _arm_text(a: ArmData, workcell: bool = True, fallback: bool = True) -> str:
    c = a.config
    if not c.filtered:
        return f"No filter, {c.workcell}" if workcell else "No filter"
    text = kind_label(c.predicate)
    lab = _point_label(c)
    if lab:
        text += f" {lab}" + ("*" if a.refined else "")
    if fallback:
        text += f", {fallback_label(c)}"
    if c.noise_kind != "none":
        text += f", {c.noise_kind} {mm(c.noise_sigma_m)} mm"
    return text


def save(fig, stem: Path, pdf: bool = True) -> list[Path]:
    """Write ``fig`` as stem.png (and stem.pdf); close it; return the paths."""
    return _save(fig, stem, pdf)


# --- arms off the frontier ---------------------------------------------------------------------------------------------


def arms_dot_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return a dot chart of success and hazard per arm (Wilson intervals), the unfiltered arm as the reference."""
    plt = _plt()
    base = next((a for a in arms if not a.config.filtered and a.n), None)
    shown = ([base] if base else []) + [a for a in arms if a.config.filtered]
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 2.1 + 0.35 * len(shown)), sharey=True)
    for ax, what in zip(axes, ("success", "hazard")):
        for i, a in enumerate(shown):
            k = sum(e.success for e in a.episodes.values()) if what == "success" else \
                sum(e.hazard(allowance_m) for e in a.episodes.values())
            r = k / a.n
            st = predicate_style(a.config.predicate)
            lo, hi = _ci(k, a.n, r)
            ax.errorbar([r], [i], xerr=[[lo], [hi]], fmt=st.marker, color=st.color, ecolor=st.color, capsize=2,
                        markersize=12 if st is UNFILTERED else 6, gid=f"{what}:{a.id}")
        ax.set_xlim(-0.03, 1.03)
        ax.set_xlabel("Task success rate" if what == "success" else f"Hazard rate (allowance {mm(allowance_m)} mm)")
        ax.grid(alpha=0.3, axis="x")
    axes[0].set_yticks(range(len(shown)))
    axes[0].set_yticklabels([f"{_arm_text(a, workcell=False)} (n = {a.n})" for a in shown], fontsize=7)
    fig.suptitle(figure_title(title, arms, width=100), fontsize=9)
    fig.supxlabel(INTERVAL_NOTE, fontsize=7, color="dimgray")
    fig.tight_layout()
    return fig


# --- composite sweep ------------------------------------------------------------------------------------------------

def composite_sweep_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return the composite family as curves: per span margin, its points from no floor to floor = margin.

    ``arms``: the unfiltered arm and the composite arms (retreat, exact
    geometry) on matched seeds. The no-floor endpoint is drawn with the
    conjunctive predicate's marker and the floor = margin endpoint with the
    two-site keep-out's, each curve in the composite's colour with its own
    line style; the unfiltered arm is the black star.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    comp = predicate_style("composite")
    styles = ("-", "--", ":", "-.")
    by_margin: dict[float, list[ArmData]] = defaultdict(list)
    for a in arms:
        if a.config.predicate == "composite" and a.n:
            by_margin[a.config.margin_m].append(a)
    xs, ys, labelled = [], [], []
    for i, (m, g) in enumerate(sorted(by_margin.items())):
        g.sort(key=lambda a: -1.0 if a.config.floor_m is None else a.config.floor_m)
        pts = [(a.hazard_rate(allowance_m), a.success_rate()) for a in g]
        xs += [p[0] for p in pts]
        ys += [p[1] for p in pts]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], color=comp.color, ls=styles[i % len(styles)], lw=1.2,
                label=f"Composite, span margin {mm(m)} mm (n = {g[0].n})", gid=f"composite:{mm(m)}")
        for a, (x, y) in zip(g, pts):
            f = a.config.floor_m
            end = "conjunctive" if f is None else "two_site" if abs(f - m) < 1e-12 else None
            st = predicate_style(end) if end else comp
            ax.plot([x], [y], marker=st.marker, color=st.color, ls="none", markersize=6, gid=f"point:{a.id}")
            labelled.append((x, y, f"{mm(m)}/{'none' if f is None else mm(f)}"))
    base = next((a for a in arms if not a.config.filtered and a.n), None)
    if base is not None:
        x, y = base.hazard_rate(allowance_m), base.success_rate()
        xs.append(x)
        ys.append(y)
        ax.plot([x], [y], marker=UNFILTERED.marker, color=UNFILTERED.color, ls="none", markersize=12, label="No filter")
    xlim, ylim = _span(min(xs, default=0), max(xs, default=1)), _span(min(ys, default=0), max(ys, default=1))
    _rate_axes(ax, xlim, ylim, f"Hazard rate (allowance {mm(allowance_m)} mm)", figure_title(title, arms), 9)
    fig.tight_layout()
    # One label per set of coincident points ("20/5, 20/10"), placed clear of the others and of the markers.
    from .layout import Label, place_labels

    groups = coincident_groups([(x, y) for x, y, _ in labelled])
    place_labels(ax, [Label(labelled[g[0]][0], labelled[g[0]][1], ", ".join(labelled[i][2] for i in g)) for g in groups],
                 markers=list(zip(xs, ys)))
    return fig
