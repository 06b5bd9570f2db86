"""Safety-utility frontier figures: task success against residual hazard, one panel per workcell."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from ..stats import wilson
from .data import ArmData
from ..filter.registry import label as kind_label
from .tables import mm


def frontier_series(arms: list[ArmData], allowance_m: float) -> dict[str, list[dict]]:
    """Return {series label: [points]} for one workcell's arms; each point has x=hazard, y=success, label, n.

    One series per predicate (per predicate and fallback when several
    fallbacks were run); points sorted by margin; "No filter" is its own
    one-point series. Arms with sensing noise are left out.
    """
    arms = [a for a in arms if a.config.noise_kind == "none" and a.n]
    fbs_per_pred = defaultdict(set)
    for a in arms:
        if a.config.filtered:
            fbs_per_pred[a.config.predicate].add(a.config.fallback)
    series: dict[str, list[dict]] = defaultdict(list)
    for a in arms:
        c = a.config
        if not c.filtered:
            key, label = "No filter", "none"
        else:
            key = kind_label(c.predicate)
            if len(fbs_per_pred[c.predicate]) > 1:
                key += f" ({kind_label(c.fallback)})"
            label = mm(c.margin_m) if c.floor_m is None else f"{mm(c.margin_m)}/{mm(c.floor_m)}"
            if c.margin_m is None:
                label = "-"
        k_s = sum(e.success for e in a.episodes.values())
        k_h = sum(e.hazard(allowance_m) for e in a.episodes.values())
        series[key].append({"x": k_h / a.n, "y": k_s / a.n, "label": label, "n": a.n, "arm_id": a.id,
                            "x_ci": wilson(k_h, a.n), "y_ci": wilson(k_s, a.n),
                            "margin": c.margin_m or 0.0, "floor": c.floor_m if c.floor_m is not None else -1.0})
    for pts in series.values():
        pts.sort(key=lambda p: (p["margin"], p["floor"]))
    return dict(series)


def frontier_figure(groups: dict[str, list[ArmData]], allowance_m: float, error_bars: bool = False):
    """Return a matplotlib Figure with one frontier panel per workcell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(1, len(groups))
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 4.2), squeeze=False)
    for ax, (title, arms) in zip(axes[0], groups.items()):
        for key, pts in frontier_series(arms, allowance_m).items():
            xs, ys = [p["x"] for p in pts], [p["y"] for p in pts]
            if key == "No filter":
                ax.plot(xs, ys, linestyle="none", marker="*", markersize=14, color="black", label=key, gid=key)
            else:
                ax.plot(xs, ys, marker="o", label=key, gid=key)
            if error_bars:
                ax.errorbar(xs, ys, xerr=[[p["x"] - p["x_ci"][0] for p in pts], [p["x_ci"][1] - p["x"] for p in pts]],
                            yerr=[[p["y"] - p["y_ci"][0] for p in pts], [p["y_ci"][1] - p["y"] for p in pts]],
                            fmt="none", ecolor="gray", alpha=0.5, lw=0.8)
            for p in pts:
                if key != "No filter":
                    ax.annotate(p["label"], (p["x"], p["y"]), textcoords="offset points", xytext=(4, 4), fontsize=7)
        ax.set_xlabel(f"Residual hazard rate (allowance {mm(allowance_m)} mm)")
        ax.set_ylabel("Task success rate")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def write_frontier(groups: dict[str, list[ArmData]], allowance_m: float, out_dir: Path, error_bars: bool = False) -> list[Path]:
    """Write frontier.png and frontier.pdf into ``out_dir``; return their paths."""
    import matplotlib.pyplot as plt

    fig = frontier_figure(groups, allowance_m, error_bars)
    paths = [out_dir / "frontier.png", out_dir / "frontier.pdf"]
    for p in paths:
        fig.savefig(p, dpi=160)
    plt.close(fig)
    return paths
