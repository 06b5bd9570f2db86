"""A workcell's top view as a PNG: bench, robot base, route, pick and place, modules, dimensions.

Drawn from the spec alone (bench frame, millimetres), with matplotlib's Agg
backend so it works with no display.
"""

from __future__ import annotations

import math
from pathlib import Path

from .derived import module_geometry
from .spec import BENCH_HALF_M, REACH_M, WorkcellSpec


def _rect(ax, cx, cy, along, across, yaw_deg, **kw):
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Affine2D

    r = Rectangle((-along / 2, -across / 2), along, across, **kw)
    r.set_transform(Affine2D().rotate_deg(yaw_deg).translate(cx, cy) + ax.transData)
    ax.add_patch(r)


def _libero_objects(ax, spec: WorkcellSpec) -> None:
    # The LIBERO scene's other movable objects where the init state puts them (read from its files).
    from . import libero_tasks as ls

    lib = spec.libero
    task = ls.resolve_task(lib.suite, lib.task)
    facts, state = lib.facts(), task.init_states()[lib.init_state]
    for k, name in enumerate(facts.objects):
        if name in (facts.payload, facts.goal):
            continue
        a = 1 + ls.ROBOT_NQ + 7 * k
        x, y = state[a] * 1000, state[a + 1] * 1000
        if name in lib.replaces:  # taken out of the scene: drawn where it would have stood
            ax.plot(x, y, "x", color="0.55", ms=6, zorder=3)
            ax.annotate(f"{name} (replaced by a module)", (x, y), (x + 12, y - 18), fontsize=6, color="0.45")
            continue
        ax.plot(x, y, "s", color="#a08060", ms=6, zorder=3)
        ax.annotate(name, (x, y), (x + 12, y - 18), fontsize=6, color="#705030")
    ax.annotate(f"payload: {facts.payload}", (spec.pick_m[0] * 1000, spec.pick_m[1] * 1000),
                (spec.pick_m[0] * 1000 + 15, spec.pick_m[1] * 1000 - 60), fontsize=7)
    ax.annotate(f"goal: {facts.goal}", (spec.place_m[0] * 1000, spec.place_m[1] * 1000),
                (spec.place_m[0] * 1000 + 15, spec.place_m[1] * 1000 + 45), fontsize=7)


def write_topview(spec: WorkcellSpec, path: str | Path, w_range_mm: tuple[float, float] | None = None) -> Path:
    """Write the top view of ``spec`` to ``path`` (PNG) and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    mm = 1000.0
    hx, hy = (h * mm for h in BENCH_HALF_M)
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=120)
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, facecolor="#f3efe6", edgecolor="#8a7f6a", lw=1.2, zorder=0))
    base = spec.robot_base_m()
    bx, by = base[0] * mm, base[1] * mm
    ax.add_patch(Circle((bx, by), 60, facecolor="#b0b0b0", edgecolor="k", zorder=2))
    ax.annotate("robot base", (bx, by), (bx + 70, by - 110), fontsize=8)
    ax.add_patch(Circle((bx, by), REACH_M * mm, fill=False, ls=":", color="grey", lw=0.8, zorder=1))
    if spec.libero is not None:
        _libero_objects(ax, spec)
    (px, py), (qx, qy) = ((v * mm for v in spec.pick_m), (v * mm for v in spec.place_m))
    ax.plot([px, qx], [py, qy], "--", color="#2060c0", lw=1.2, zorder=3, label="route (pick to place)")
    ax.plot(px, py, "o", color="#2060c0", ms=7, zorder=4)
    ax.annotate("pick", (px, py), (px + 15, py - 35), fontsize=8)
    ax.add_patch(Circle((qx, qy), spec.place_radius_m * mm, facecolor="#30b050", alpha=0.35, edgecolor="#208040", zorder=3))
    ax.annotate("place", (qx, qy), (qx + 15, qy + 20), fontsize=8)
    ax.annotate(f"route {math.dist((px, py), (qx, qy)):.0f} mm", ((px + qx) / 2, (py + qy) / 2),
                ((px + qx) / 2 - 230, (py + qy) / 2 + 60), fontsize=8, color="#2060c0")
    for g, m in zip(module_geometry(spec), spec.modules):
        cx, cy = (v * mm for v in m.center_m)
        along, across, _ = (v * mm for v in m.busbar_m)
        case = 2 * (m.centre_offset_m * mm + along / 2 + 10)
        _rect(ax, cx, cy, case, across + 20, m.yaw_deg, facecolor="#5a6878", alpha=0.6, zorder=4)
        for j, (tx, ty) in enumerate(g.terminal_centers):
            _rect(ax, tx * mm, ty * mm, along, across, m.yaw_deg, facecolor=("#d02020", "#202020")[j], zorder=5)
        ax.annotate(f"module[{g.index}]: 2s = {g.gap_m * mm:g} mm, top {m.height_m * mm:g} mm,\n"
                    f"{g.route_distance_m * mm:.0f} mm from route",
                    (cx, cy), (cx + 60, cy + 50 + 40 * g.index), fontsize=7,
                    arrowprops=dict(arrowstyle="-", color="0.4", lw=0.6))
    title = f"{spec.name}: top view, bench frame (mm)"
    if spec.libero is not None:
        lib = spec.libero
        title = (f"{spec.name}: top view, task frame (mm)\n{lib.suite} task {lib.task_index}, init state {lib.init_state}, "
                 f"on the {lib.facts().kind}")
    if w_range_mm:
        title += f"\n{spec.payload}: half-extent w {w_range_mm[0]:g}-{w_range_mm[1]:g} mm"
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x (mm, away from the robot)")
    ax.set_ylabel("y (mm, robot's left)")
    ax.set_xlim(bx - 100, hx + 40)
    ax.set_ylim(-hy - 40, hy + 40)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="lower right", fontsize=7, frameon=True)
    fig.tight_layout()
    path = Path(path)
    # No creation date or program version in the file: the same workcell draws the same bytes.
    fig.savefig(path, metadata={".pdf": {"CreationDate": None, "Creator": None, "Producer": None},
                                ".png": {"Software": None}}.get(path.suffix.lower()))
    plt.close(fig)
    return path
