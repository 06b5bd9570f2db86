"""Geometry derived from a workcell spec: terminal centres, the span condition, layout warnings.

Pure arithmetic on the spec (no simulator). The payload's half-extent range
is passed in: :func:`payload_half_extents` computes it from the dimensions of
twoterm's own payload kinds; a mesh payload's comes from the built model
(:meth:`Workcell.payload_half_extents`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .payloads import frame_points, half_extent_range
from .spec import WorkcellSpec

#: Margins at which ``twoterm workcells show`` states the span condition (the frontier's defaults), metres.
DEFAULT_MARGINS_M = (0.005, 0.010, 0.020, 0.030)
#: A pick or place spot closer than this to a module's case footprint puts the payload on the module
#: (metres): a resting payload's horizontal half-extent is at least this (the carton edge-on is 18 mm).
UNDER_SPOT_M = 0.02


def case_half_extents(module) -> tuple[float, float, float]:
    """Return the module case's half-extents (along the terminal axis, across it, up), metres: 10 mm beyond the busbars.

    The builders make the case from it (``builders.module_body``); it lives here, in plain arithmetic, so
    ``twoterm workcells show`` warns about a spot on a case without importing numpy.
    """
    along, across, tall = module.busbar_m
    return (module.centre_offset_m + along / 2 + 0.010, across / 2 + 0.010, (module.height_m - tall) / 2)


@dataclass(frozen=True)
class ModuleGeometry:
    """One module's derived geometry, bench frame, metres."""

    index: int
    terminal_centers: tuple[tuple[float, float], tuple[float, float]]
    gap_m: float  # 2s: between the busbars' facing surfaces
    half_separation_m: float  # s
    route_distance_m: float  # module centre to the straight pick-place segment
    span: dict[float, bool]  # margin -> whether w_max + margin >= s


def _segment_distance(p, a, b) -> float:
    ax, ay = a
    bx, by = b
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
    return math.dist(p, (ax + t * dx, ay + t * dy))


def payload_half_extents(spec: WorkcellSpec) -> tuple[float, float] | None:
    """Return (min, max) over yaw of the payload's horizontal half-extent (metres), or None for a mesh payload.

    The same value :meth:`Workcell.payload_half_extents` measures on the built
    model (the payload stands upright about its own z axis), without building it.
    """
    pts = frame_points(spec.payload)
    return None if pts is None else half_extent_range([(x, y) for x, y, _ in pts])


def span_reachable(w_m: float, rho_m: float, s_m: float) -> bool:
    """Return the span condition: the conjunctive region is reachable along the axis iff w + rho >= s."""
    return w_m + rho_m >= s_m


def module_geometry(spec: WorkcellSpec, w_max_m: float | None = None, margins_m=DEFAULT_MARGINS_M) -> list[ModuleGeometry]:
    """Return each module's derived geometry; with ``w_max_m`` the span verdicts at ``margins_m``."""
    out = []
    for i, m in enumerate(spec.modules):
        t0, t1 = m.terminal_centers_xy()
        span = {} if w_max_m is None else {r: span_reachable(w_max_m, r, m.half_separation_m) for r in margins_m}
        out.append(ModuleGeometry(i, (t0, t1), m.separation_m, m.half_separation_m,
                                  _segment_distance(m.center_m, spec.pick_m, spec.place_m), span))
    return out


def layout_warnings(spec: WorkcellSpec) -> list[str]:
    """Return warnings for layouts that load but cannot mean much.

    A module under the pick or place spot, out of the robot's reach, or (with
    a ``[layout]`` range) moved off the bench by the extreme offsets.
    """
    out = []
    for i, m in enumerate(spec.modules):
        for what, xy in (("pick", spec.pick_m), ("place", spec.place_m)):
            d = _footprint_distance(m, xy)
            if d < UNDER_SPOT_M:
                out.append(f"module[{i}]'s case is {d * 1000:.0f} mm from the {what} spot: the payload would start or end on it")
    return out + _reach_and_layout_warnings(spec)


def _footprint_distance(m, xy) -> float:
    """Return the horizontal distance from ``xy`` to the module's case footprint (0 inside it), metres.

    The footprint, not the centre: a module beside a spot with its terminal
    axis along the spot's edge (the fixed benches) is clear of a payload resting there.
    """
    hx, hy = case_half_extents(m)[:2]
    yaw = math.radians(m.yaw_deg)
    dx, dy = xy[0] - m.center_m[0], xy[1] - m.center_m[1]
    u, v = math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy
    return math.hypot(max(abs(u) - hx, 0.0), max(abs(v) - hy, 0.0))


def _reach_and_layout_warnings(spec: WorkcellSpec) -> list[str]:
    from .spec import BENCH_HALF_M, REACH_M

    out = []
    base = spec.robot_base_m()  # a LIBERO scene's robot stands elsewhere than the home-built bench's
    for i, m in enumerate(spec.modules):
        near = min(math.dist(t, base) for t in m.terminal_centers_xy())
        if near > REACH_M:
            out.append(f"module[{i}] is {near * 1000:.0f} mm from the robot's base, beyond its reach "
                       f"({REACH_M * 1000:g} mm): the payload can never come near it")
        lay = spec.layout
        if lay is None:
            continue
        # The layout's extreme offsets must keep every busbar on the bench, else some episodes build a module in mid-air.
        r = m.centre_offset_m + 0.5 * m.busbar_m[0]
        hx, hy = BENCH_HALF_M
        xs = (m.center_m[0] + lay.x_m[0] - r, m.center_m[0] + lay.x_m[1] + r)
        ys = (m.center_m[1] + lay.y_m[0] - r, m.center_m[1] + lay.y_m[1] + r)
        if xs[0] < -hx or xs[1] > hx or ys[0] < -hy or ys[1] > hy:
            out.append(f"module[{i}] with the [layout] offsets can reach x {xs[0] * 1000:.0f} to {xs[1] * 1000:.0f}, "
                       f"y {ys[0] * 1000:.0f} to {ys[1] * 1000:.0f} mm: off the bench (x within +-{hx * 1000:g}, "
                       f"y within +-{hy * 1000:g} mm)")
    return out
