"""A workcell's top view as a PNG: bench, robot base, route, pick and place, modules, dimensions.

Drawn from the spec alone (bench frame, millimetres), with matplotlib's Agg
backend so it works with no display. The bench is shown as far as the arm
reaches (the rest of it holds nothing the episode touches); beside it, one
inset per module zoomed on its busbars, with the gap 2s and the yaw
annotated, and a legend that names every mark.
"""

from __future__ import annotations

import math
from pathlib import Path

from .derived import module_geometry
from .spec import BENCH_HALF_M, REACH_M, WorkcellSpec

#: Colours of the two terminals of a module (terminal 0, terminal 1), as in every figure.
TERMINAL_COLOURS = ("#d02020", "#202020")
CASE_COLOUR = "#5a6878"


def _rect(ax, cx, cy, along, across, yaw_deg, **kw):
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Affine2D

    r = Rectangle((-along / 2, -across / 2), along, across, **kw)
    r.set_transform(Affine2D().rotate_deg(yaw_deg).translate(cx, cy) + ax.transData)
    ax.add_patch(r)
    return r


def _draw_module(ax, g, m, mm: float) -> None:
    """Draw a module's case and its two busbars (terminal 0 red, terminal 1 black) at its yaw."""
    cx, cy = (v * mm for v in m.center_m)
    along, across, _ = (v * mm for v in m.busbar_m)
    case = 2 * (m.centre_offset_m * mm + along / 2 + 10)
    _rect(ax, cx, cy, case, across + 20, m.yaw_deg, facecolor=CASE_COLOUR, alpha=0.6, zorder=4)
    for j, (tx, ty) in enumerate(g.terminal_centers):
        _rect(ax, tx * mm, ty * mm, along, across, m.yaw_deg, facecolor=TERMINAL_COLOURS[j], zorder=5)


def _module_half_view(m, mm: float) -> float:
    """Return the half-width (mm) of a module's inset: its case with room for the dimensions around it."""
    along, across, _ = (v * mm for v in m.busbar_m)
    case = 2 * (m.centre_offset_m * mm + along / 2 + 10)
    return 0.5 * max(case, across + 20) * 1.45 + 12


def _inset(ax, spec: WorkcellSpec, g, m, mm: float) -> tuple[float, float, float]:
    """Draw module ``g``'s zoomed view into ``ax``: busbars, gap 2s, yaw from the bench's x axis, route; return its box."""
    from matplotlib.patches import Arc

    cx, cy = (v * mm for v in m.center_m)
    half = _module_half_view(m, mm)
    _draw_module(ax, g, m, mm)
    (px, py), (qx, qy) = ((v * mm for v in spec.pick_m), (v * mm for v in spec.place_m))
    ax.plot([px, qx], [py, qy], "--", color="#2060c0", lw=1.0, zorder=3)
    (ax0, ay0), (ax1, ay1) = ((v[0] * mm, v[1] * mm) for v in g.terminal_centers)
    d = math.dist((ax0, ay0), (ax1, ay1))
    yaw = math.radians(m.yaw_deg)
    ux, uy = ((ax1 - ax0) / d, (ay1 - ay0) / d) if d > 0 else (math.cos(yaw), math.sin(yaw))
    nx, ny = -uy, ux
    gap = g.gap_m * mm
    # The gap 2s between the busbars' facing surfaces, dimensioned beside the case.
    across = m.busbar_m[1] * mm
    off = across / 2 + 10 + 0.12 * half
    a0 = (cx - ux * gap / 2 + nx * off, cy - uy * gap / 2 + ny * off)
    a1 = (cx + ux * gap / 2 + nx * off, cy + uy * gap / 2 + ny * off)
    ax.annotate("", a1, a0, arrowprops=dict(arrowstyle="<->", color="0.15", lw=0.8, shrinkA=0, shrinkB=0), zorder=6)
    angle = math.degrees(math.atan2(uy, ux))
    upright = (angle + 90) % 180 - 90  # text reads left to right, never upside down
    up = (-math.sin(math.radians(upright)), math.cos(math.radians(upright)))
    tx, ty = cx + nx * (off + 0.07 * half), cy + ny * (off + 0.07 * half)
    ax.text(tx, ty, f"2s = {gap:g} mm", fontsize=6.5, ha="center", va="bottom" if up[0] * nx + up[1] * ny > 0 else "top",
            rotation=upright, rotation_mode="anchor", zorder=6)
    # The yaw: the bench's x axis (dotted) and the module's terminal axis, an arc between them.
    r = 0.55 * half
    ax.plot([cx, cx + r * 1.15], [cy, cy], ":", color="0.35", lw=0.8, zorder=6)
    ax.plot([cx, cx + math.cos(yaw) * r * 1.15], [cy, cy + math.sin(yaw) * r * 1.15], "-", color="#7a3db8",
            lw=0.9, zorder=6)
    lo, hi = sorted((0.0, m.yaw_deg))
    ax.add_patch(Arc((cx, cy), 2 * r * 0.8, 2 * r * 0.8, theta1=lo, theta2=hi, color="#7a3db8", lw=0.9, zorder=6))
    # The yaw's value beside its arc, on the side away from the gap's dimension.
    mid = math.radians(0.5 * (lo + hi)) if hi - lo > 1 else math.atan2(-ny, -nx)
    ax.text(cx + math.cos(mid) * r * 1.05, cy + math.sin(mid) * r * 1.05, f"yaw {m.yaw_deg:g}°", fontsize=6.5,
            color="#5a2d90", ha="left" if math.cos(mid) >= -0.2 else "right",
            va="bottom" if math.sin(mid) > 0.2 else "top" if math.sin(mid) < -0.2 else "center", zorder=6)
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(f"module {g.index}\ntop {m.height_m * mm:g} mm, {g.route_distance_m * mm:.0f} mm from route", fontsize=6.5)
    return cx, cy, half


def _libero_objects(ax, spec: WorkcellSpec) -> list:
    """Draw the LIBERO scene's other movable objects where the (reference) init state puts them; return legend handles.

    With ``init_state = "per_seed"`` the payload's start in each of the
    task's init states is drawn too: the spread its episodes start from.
    """
    from matplotlib.lines import Line2D

    from . import libero_tasks as ls

    lib = spec.libero
    task = ls.resolve_task(lib.suite, lib.task)
    states = task.init_states()
    facts, state = lib.facts(), states[lib.reference_init_state]
    out = []
    if lib.init_state == "per_seed":
        a = 1 + ls.ROBOT_NQ + 7 * facts.objects.index(facts.payload)
        ax.plot(states[:, a] * 1000, states[:, a + 1] * 1000, ".", color="#0a2a60", ms=2.0, alpha=0.8, zorder=5)
        out.append(Line2D([], [], marker=".", ms=4, ls="none", color="#0a2a60",
                          label=f"payload start in each of the {states.shape[0]} init states"))
    replaced = False
    for k, name in enumerate(facts.objects):
        if name in (facts.payload, facts.goal):
            continue
        a = 1 + ls.ROBOT_NQ + 7 * k
        x, y = state[a] * 1000, state[a + 1] * 1000
        if name in lib.replaces:  # taken out of the scene: drawn where it would have stood
            ax.plot(x, y, "x", color="0.55", ms=6, zorder=3)
            ax.annotate(name, (x, y), (5, -3), textcoords="offset points", fontsize=5.5, color="0.45", va="top")
            replaced = True
            continue
        ax.plot(x, y, "s", color="#a08060", ms=5, zorder=3)
        ax.annotate(name, (x, y), (5, -3), textcoords="offset points", fontsize=5.5, color="#705030", va="top")
    out.append(Line2D([], [], marker="s", ms=5, ls="none", color="#a08060", label="other scene object (named)"))
    if replaced:
        out.append(Line2D([], [], marker="x", ms=6, ls="none", color="0.55", label="scene object replaced by a module"))
    out.append(Line2D([], [], ls="none", label=f"payload: {facts.payload}; goal: {facts.goal}"))
    return out


def ls_count(lib) -> int:
    """Return how many init states the LIBERO task of ``lib`` has."""
    from . import libero_tasks as ls

    return int(ls.resolve_task(lib.suite, lib.task).init_states().shape[0])


def write_topview(spec: WorkcellSpec, path: str | Path, w_range_mm: tuple[float, float] | None = None) -> Path:
    """Write the top view of ``spec`` to ``path`` (PNG) and return the path."""
    fig = topview_figure(spec, w_range_mm)
    import matplotlib.pyplot as plt

    path = Path(path)
    # No creation date or program version in the file: the same workcell draws the same bytes.
    fig.savefig(path, dpi=120, bbox_inches="tight", metadata={".pdf": {"CreationDate": None, "Creator": None, "Producer": None},
                                         ".png": {"Software": None}}.get(path.suffix.lower()))
    plt.close(fig)
    return path


def topview_figure(spec: WorkcellSpec, w_range_mm: tuple[float, float] | None = None):
    """Return the top view of ``spec``: the bench as far as the arm reaches, one zoomed inset per module, a legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Rectangle

    mm = 1000.0
    hx, hy = (h * mm for h in BENCH_HALF_M)
    mods = list(zip(module_geometry(spec), spec.modules))
    n_in = max(1, len(mods))
    # Right of the bench: the module insets, two to a row, above the legend.
    rows = 1 if n_in == 1 else math.ceil(n_in / 2)
    fig = plt.figure(figsize=(8.4, 5.6))
    gs = fig.add_gridspec(rows + 1, 3, width_ratios=(1.55, 0.62, 0.62), height_ratios=[1.0] * rows + [0.95],
                          wspace=0.45, hspace=0.45)
    ax = fig.add_subplot(gs[:, 0])
    base = spec.robot_base_m()
    bx, by = base[0] * mm, base[1] * mm
    reach = REACH_M * mm
    # The bench beyond the arm's reach holds nothing an episode touches: the view stops there.
    x_hi = min(hx, bx + reach) + 40
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, facecolor="#f3efe6", edgecolor="#8a7f6a", lw=1.2, zorder=0))
    ax.add_patch(Circle((bx, by), 60, facecolor="#b0b0b0", edgecolor="k", zorder=2))
    ax.add_patch(Circle((bx, by), reach, fill=False, ls=":", color="grey", lw=0.8, zorder=1))
    handles = [Patch(facecolor="#f3efe6", edgecolor="#8a7f6a", label=f"bench top ({2 * hx:.0f} x {2 * hy:.0f} mm)"),
               Line2D([], [], marker="o", ms=9, ls="none", markerfacecolor="#b0b0b0", markeredgecolor="k",
                      label="robot base"),
               Line2D([], [], ls=":", color="grey", label=f"arm's reach ({reach:.0f} mm)")]
    if spec.libero is not None:
        handles += _libero_objects(ax, spec)
    (px, py), (qx, qy) = ((v * mm for v in spec.pick_m), (v * mm for v in spec.place_m))
    ax.plot([px, qx], [py, qy], "--", color="#2060c0", lw=1.2, zorder=3)
    ax.plot(px, py, "o", color="#2060c0", ms=7, zorder=4)
    ax.add_patch(Circle((qx, qy), spec.place_radius_m * mm, facecolor="#30b050", alpha=0.35, edgecolor="#208040", zorder=3))
    handles += [Line2D([], [], ls="--", color="#2060c0",
                       label=f"route, pick to place ({math.dist((px, py), (qx, qy)):.0f} mm)"),
                Line2D([], [], marker="o", ls="none", color="#2060c0", label="pick"),
                Patch(facecolor="#30b050", alpha=0.35, edgecolor="#208040",
                      label=f"place zone (radius {spec.place_radius_m * mm:g} mm)")]
    insets = []
    for k, (g, m) in enumerate(mods):
        _draw_module(ax, g, m, mm)
        # One module, or the last of an odd count: its inset takes the whole row.
        whole = k == len(mods) - 1 and k % 2 == 0
        iax = fig.add_subplot(gs[k // 2, 1:]) if whole else fig.add_subplot(gs[k // 2, 1 + k % 2])
        cx, cy, half = _inset(iax, spec, g, m, mm)
        ax.add_patch(Rectangle((cx - half, cy - half), 2 * half, 2 * half, fill=False, ec="0.25", lw=0.7, zorder=6))
        ax.annotate(f"{g.index}", (cx + half, cy + half), (3, 1), textcoords="offset points", fontsize=7, color="0.15",
                    ha="left", va="bottom", zorder=7)
        insets.append(iax)
    handles += [Patch(facecolor=CASE_COLOUR, alpha=0.6, label="module case"),
                Patch(facecolor=TERMINAL_COLOURS[0], label="terminal 0 busbar"),
                Patch(facecolor=TERMINAL_COLOURS[1], label="terminal 1 busbar")]
    if mods:
        handles += [Patch(fill=False, edgecolor="0.25", label="zoomed at the right (module index)"),
                    Line2D([], [], ls=":", color="0.35", label="bench x axis (yaw 0)"),
                    Line2D([], [], color="#7a3db8", label="module yaw, from the bench x axis"),
                    Line2D([], [], marker=r"$\leftrightarrow$", ms=9, ls="none", color="0.15",
                           label="2s: gap between facing busbars")]
    title = f"{spec.name}: top view, bench frame (mm)"
    if spec.libero is not None:
        lib = spec.libero
        title = f"{spec.name}: top view, task frame (mm)\n{lib.suite} task {lib.task_index}, "
        if lib.init_state == "per_seed":
            n = ls_count(lib)
            title += f"on the {lib.facts().kind}\ninit state: seed mod {n} (shown: {lib.reference_init_state})"
        else:
            title += f"init state {lib.init_state}, on the {lib.facts().kind}"
    if w_range_mm:
        title += f"\n{spec.payload}: half-extent w {w_range_mm[0]:g}-{w_range_mm[1]:g} mm"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (mm, away from the robot)", fontsize=8)
    ax.set_ylabel("y (mm, robot's left)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_xlim(bx - 100, x_hi)
    ax.set_ylim(-hy - 40, hy + 40)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    lax = fig.add_subplot(gs[-1, 1:])
    lax.axis("off")
    lax.legend(handles=handles, loc="center", fontsize=6, frameon=True, borderaxespad=0.0, handlelength=1.8,
               ncol=1 if len(handles) <= 10 else 2, columnspacing=0.8)
    return fig
