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

from ..filter.registry import label as kind_label
from ..stats import wilson
# frontier_arms and off_frontier_arms live in .data (the frontier table chooses its rows by them too); imported here
# for the figures and for callers that find them in this module.
from .data import ArmData, frontier_arms, noise_operating_points, off_frontier_arms, pooled_activations
from .styles import UNFILTERED, fallback_style, predicate_style
from .tables import fallback_label, mm

#: The smallest range a rate axis shows (a fraction of 1).
MIN_SPAN = 0.25
#: Points closer than this (in rate units) on both axes are drawn side by side.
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


def clusters(points: list[tuple[float, float]]) -> list[int]:
    """Return, per point, its rank among the points it coincides with (0 for the first or a lone point)."""
    rank, seen = [], []
    for x, y in points:
        r = sum(1 for x0, y0 in seen if abs(x - x0) < COINCIDENT and abs(y - y0) < COINCIDENT)
        rank.append(r)
        seen.append((x, y))
    return rank


def offsets(points: list[tuple[float, float]], step_pt: float = 9.0) -> list[tuple[float, float]]:
    """Return a display offset (points) per point: coincident points are spread side by side, the rest stay put."""
    out = [(0.0, 0.0)] * len(points)
    clusters: list[list[int]] = []
    for i, (x, y) in enumerate(points):
        for cl in clusters:
            x0, y0 = points[cl[0]]
            if abs(x - x0) < COINCIDENT and abs(y - y0) < COINCIDENT:
                cl.append(i)
                break
        else:
            clusters.append([i])
    for cl in clusters:
        if len(cl) > 1:
            for j, i in enumerate(cl):
                out[i] = ((j - (len(cl) - 1) / 2) * step_pt, 0.0)
    return out


def _note_zoom(ax, xlim, ylim, fig_note: list[str], xname="hazard", yname="success") -> None:
    parts = [f"{name} from {lim[0] + 0.03 * (lim[1] - lim[0]) / 1.06:.2f}" for name, lim in ((xname, xlim), (yname, ylim))
             if lim[0] > 0]
    if parts:
        ax.text(0.99, 0.01, "axes do not start at 0: " + ", ".join(parts), transform=ax.transAxes, ha="right",
                va="bottom", fontsize=6, color="dimgray")


def _legend(ax) -> None:
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=True)


def frontier_figure(groups: dict[str, list[ArmData]], allowance_m: float, error_bars: bool = True):
    """Return a matplotlib Figure with one frontier panel per workcell and policy."""
    import matplotlib.transforms as mtrans

    plt = _plt()
    n = max(1, len(groups))
    fig, axes = plt.subplots(n, 1, figsize=(7.2, 4.2 * n), squeeze=False)
    for ax, (title, arms) in zip(axes[:, 0], groups.items()):
        series = frontier_series(arms, allowance_m)
        allpts = [p for pts in series.values() for p in pts]
        offs = dict(zip([id(p) for p in allpts], offsets([(p["x"], p["y"]) for p in allpts])))
        # Labels of coincident points stack upwards, one line each, so "5 mm" and "10 mm" never overprint.
        labelled = [p for p in allpts if p["predicate"] != "none"]
        stack = dict(zip([id(p) for p in labelled], clusters([(p["x"], p["y"]) for p in labelled])))
        refined_drawn = False
        for key, pts in series.items():
            first = pts[0]
            st = UNFILTERED if key == "No filter" else predicate_style(first["predicate"])
            ls = st.linestyle
            if key != "No filter" and "(" in key:
                ls = fallback_style(first["fallback"]).linestyle
            n_txt = ", ".join(sorted({str(p["n"]) for p in pts}))
            legend = f"{key} (n = {n_txt})" if key == "No filter" else \
                f"{kind_label(first['predicate'])}, {kind_label(first['fallback'])} (n = {n_txt})"
            xs, ys = [p["x"] for p in pts], [p["y"] for p in pts]
            if key != "No filter" and len(pts) > 1:
                ax.plot(xs, ys, linestyle=ls, color=st.color, lw=1.2, alpha=0.8, zorder=2)
            # The Line2D carrying the series' gid holds its true coordinates (markers drawn below may be offset).
            ax.plot(xs, ys, linestyle="none", marker=st.marker, color=st.color, markersize=0, gid=key, label="_" + key)
            for i, p in enumerate(pts):
                dx, dy = offs[id(p)]
                tr = mtrans.offset_copy(ax.transData, fig=fig, x=dx, y=dy, units="points")
                size = 15 if key == "No filter" else 7
                ax.plot([p["x"]], [p["y"]], linestyle="none", marker=st.marker, markersize=size, color=st.color,
                        markeredgecolor="white" if key != "No filter" else "black", markeredgewidth=0.6, transform=tr,
                        zorder=4, label=legend if i == 0 else None)
                if p["refined"]:
                    ax.plot([p["x"]], [p["y"]], linestyle="none", marker="o", markersize=13, markerfacecolor="none",
                            markeredgecolor=st.color, markeredgewidth=1.2, transform=tr, zorder=3,
                            label=None if refined_drawn else "refined margin (ring)")
                    refined_drawn = True
                if error_bars:
                    # max(0, .): the Wilson bound of a rate of exactly 0 or 1 can miss it by a rounding error.
                    ax.errorbar([p["x"]], [p["y"]], xerr=[[max(0.0, p["x"] - p["x_ci"][0])], [max(0.0, p["x_ci"][1] - p["x"])]],
                                yerr=[[max(0.0, p["y"] - p["y_ci"][0])], [max(0.0, p["y_ci"][1] - p["y"])]], fmt="none", ecolor=st.color,
                                alpha=0.45, lw=0.9, capsize=2, transform=tr, zorder=1)
                if key != "No filter":
                    ax.annotate(p["label"] + ("*" if p["refined"] else ""), (p["x"], p["y"]), textcoords="offset points",
                                xytext=(max(dx, 0) + 6, 5 + 9 * stack[id(p)]), fontsize=7, color=st.color)
        los = [p["x_ci"][0] for p in allpts] or [0.0]
        his = [p["x_ci"][1] for p in allpts] or [1.0]
        xlim = _span(min(los), max(his))
        ylim = _span(min([p["y_ci"][0] for p in allpts] or [0.0]), max([p["y_ci"][1] for p in allpts] or [1.0]))
        _rate_axes(ax, xlim, ylim, f"Residual hazard rate (allowance {mm(allowance_m)} mm)", title, 10)
    fig.tight_layout()
    return fig


def _rate_axes(ax, xlim, ylim, xlabel: str, title: str, fontsize: int) -> None:
    """Finish a success-against-hazard panel: its limits (with the zoom note), labels, title, grid and legend."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    _note_zoom(ax, xlim, ylim, [])
    ax.set_xlabel(xlabel)
    ax.set_ylabel("Task success rate")
    ax.set_title(title, fontsize=fontsize)
    ax.grid(alpha=0.3)
    _legend(ax)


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


def fallback_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return success and hazard per fallback, grouped by predicate operating point, with Wilson intervals."""
    plt = _plt()
    points: dict[tuple, list[ArmData]] = defaultdict(list)
    base = next((a for a in arms if not a.config.filtered), None)
    for a in arms:
        c = a.config
        if c.filtered and c.noise_kind == "none":
            points[(c.predicate, c.margin_m, c.floor_m)].append(a)
    points = {k: v for k, v in points.items() if len({a.config.fallback for a in v}) >= 2}
    keys = sorted(points, key=lambda k: (k[0], k[1] or 0, k[2] if k[2] is not None else -1))
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8))
    seen: set = set()
    for ax, what in zip(axes, ("success", "hazard")):
        for gi, k in enumerate(keys):
            v = sorted(points[k], key=lambda a: fallback_label(a.config))
            for j, a in enumerate(v):
                x = gi + (j - (len(v) - 1) / 2) * 0.16
                kk = sum(e.success for e in a.episodes.values()) if what == "success" else \
                    sum(e.hazard(allowance_m) for e in a.episodes.values())
                r = kk / a.n
                st = fallback_style(a.config.fallback)
                name = fallback_label(a.config)
                lab = f"{name} (n = {a.n})" if (name, what) not in seen and what == "success" else None
                seen.add((name, what))
                ax.errorbar([x], [r], yerr=[[_ci(kk, a.n, r)[0]], [_ci(kk, a.n, r)[1]]], fmt=st.marker, color=st.color,
                            ecolor=st.color, capsize=2, markersize=6, label=lab, gid=f"{what}:{a.config.fallback}")
        if base is not None:
            r = base.success_rate() if what == "success" else base.hazard_rate(allowance_m)
            ax.axhline(r, color="black", ls=":", lw=1)
            ax.plot([-0.45], [r], marker="*", color="black", markersize=12, linestyle="none",
                    label=f"No filter (n = {base.n})" if what == "success" else None)
        ax.set_xticks(range(len(keys)))
        ax.set_xticklabels([f"{kind_label(p)}\n{_op_label(m, f)}" for p, m, f in keys], fontsize=8)
        ax.set_xlim(-0.6, len(keys) - 0.4)
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("Task success rate" if what == "success" else f"Hazard rate (allowance {mm(allowance_m)} mm)")
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_title("Success", fontsize=9)
    axes[1].set_title("Hazard", fontsize=9)
    fig.suptitle(title, fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 0.9), frameon=True)
    fig.tight_layout()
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
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    _legend(ax)
    fig.tight_layout()
    return fig


# --- occupancy ---------------------------------------------------------------------------------------------------------


def occupancy_figure(arms: list[ArmData]):
    """Return the activation share of each predicate evaluated offline, at each margin (pooled over the arms)."""
    from ..filter.registry import occupancy_predicates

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


def clearance_figure(title: str, arms: list[ArmData], allowance_m: float):
    """Return the distribution over episodes of the tightest simultaneous clearance, one row per arm."""
    import numpy as np

    plt = _plt()
    arms = [a for a in arms if a.n]
    fig, ax = plt.subplots(figsize=(7.2, 0.9 + 0.32 * max(1, len(arms))))
    labels = []
    for i, a in enumerate(arms):
        vals = np.array(sorted(min(e.tightest_m * 1000, CLEARANCE_CAP_MM) for e in a.episodes.values()
                               if e.tightest_m is not None))
        st = predicate_style(a.config.predicate)
        # A deterministic vertical spread (by rank) keeps equal values visible without random jitter.
        ys = i + (np.linspace(-0.25, 0.25, len(vals)) if len(vals) > 1 else np.zeros(len(vals)))
        ax.scatter(vals, ys, s=9, color=st.color, marker=st.marker if st.marker != "*" else "o", alpha=0.6,
                   linewidths=0, gid=f"arm:{a.id}")
        if len(vals):
            ax.plot([np.median(vals)] * 2, [i - 0.35, i + 0.35], color="black", lw=1.2)
        labels.append(f"{_arm_text(a)} (n = {a.n})")
    ax.axvline(allowance_m * 1000, color="red", ls="--", lw=1)
    ax.text(allowance_m * 1000, len(arms) - 0.4, f" allowance {mm(allowance_m)} mm", color="red", fontsize=7, va="bottom")
    ax.set_yticks(range(len(arms)))
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_ylim(-0.6, len(arms) - 0.1 + 0.4)
    ax.set_xlabel("Tightest simultaneous clearance of an episode (mm; min over steps of a pair's larger clearance)")
    ax.set_title(title + " (black bar: median)", fontsize=9)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def _arm_text(a: ArmData) -> str:
    c = a.config
    if not c.filtered:
        return f"No filter, {c.workcell}"
    text = kind_label(c.predicate)
    lab = _point_label(c)
    if lab:
        text += f" {lab}" + ("*" if a.refined else "")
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
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 1.2 + 0.35 * len(shown)), sharey=True)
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
    axes[0].set_yticklabels([f"{_arm_text(a)} (n = {a.n})" for a in shown], fontsize=7)
    fig.suptitle(title, fontsize=10)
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
            # Labels of coincident points stack upwards, one line each, so they never overprint.
            rank = clusters(labelled + [(x, y)])[-1]
            labelled.append((x, y))
            ax.annotate(f"{mm(m)}/{'none' if f is None else mm(f)}", (x, y), textcoords="offset points",
                        xytext=(4, 3 + 8 * rank), fontsize=7)
    base = next((a for a in arms if not a.config.filtered and a.n), None)
    if base is not None:
        x, y = base.hazard_rate(allowance_m), base.success_rate()
        xs.append(x)
        ys.append(y)
        ax.plot([x], [y], marker=UNFILTERED.marker, color=UNFILTERED.color, ls="none", markersize=12, label="No filter")
    xlim, ylim = _span(min(xs, default=0), max(xs, default=1)), _span(min(ys, default=0), max(ys, default=1))
    _rate_axes(ax, xlim, ylim, f"Hazard rate (allowance {mm(allowance_m)} mm)", title, 9)
    fig.tight_layout()
    return fig
