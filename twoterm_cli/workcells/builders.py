"""MJCF builders for the workcell parts. They build models and never step physics.

Names are a contract with the environment and the geometry provider:
``twoterm_module{m}`` (a fixed body), its geoms ``..._case``,
``..._busbar0`` / ``..._busbar1`` (opposite polarity), and one
non-colliding geom per region kind in :data:`REGIONS` (``..._midpoint``, a
point-sized sphere; ``..._gap``, the box spanning the gap between the
busbars' facing surfaces); ``twoterm_place`` marks the place target.
A new region kind is one :class:`Region` entry with its geom builder; the
environment, the MuJoCo provider and the bias wrapper handle every kind alike.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Callable

from .payloads import PAYLOAD_KINDS, welded_bar
from .spec import ModuleSpec

__all__ = ["REGIONS", "Region", "module_body", "payload_object", "place_marker", "welded_bar"]


def payload_object(kind: str, name: str = "payload"):
    """Return the robosuite object for a free-body payload kind (the welded bar is :func:`welded_bar`)."""
    k = PAYLOAD_KINDS.get(kind)
    if k is None or k.build is None:
        raise ValueError(f"payload kind {kind!r} is not a free body")
    return k.build(name)


#: Radius of the sphere that stands for a pair's midpoint (a point region).
MIDPOINT_RADIUS_M = 0.0005


@dataclass(frozen=True)
class Region:
    """A region kind the geometric baselines measure to: one non-colliding geom per module.

    ``build(name, module, zc)`` returns the geom in the module body's frame
    (x along the terminal axis, ``zc`` the busbars' centre height);
    ``point_radius`` is set when the geom is a small sphere standing for a point.
    """

    suffix: str
    build: Callable[[str, ModuleSpec, float], ET.Element]
    point_radius: float = 0.0

    def geom_name(self, index: int) -> str:
        return f"twoterm_module{index}_{self.suffix}"


def _midpoint_geom(name: str, module: ModuleSpec, zc: float) -> ET.Element:
    return _geom(name, "sphere", (MIDPOINT_RADIUS_M,), (0, 0, zc), (0, 1, 0, 0), collide=False)


def _gap_geom(name: str, module: ModuleSpec, zc: float) -> ET.Element:
    _, across, tall = module.busbar_m
    return _geom(name, "box", (module.half_separation_m, across / 2, tall / 2), (0, 0, zc),
                 (1, 1, 0, 0), collide=False)


#: Region kinds (the names predicates query by) and how each is built.
REGIONS: dict[str, Region] = {
    "midpoints": Region("midpoint", _midpoint_geom, point_radius=MIDPOINT_RADIUS_M),
    "gaps": Region("gap", _gap_geom),
}


def _geom(name: str, kind: str, size, pos, rgba, collide: bool = True) -> ET.Element:
    attrs = {"name": name, "type": kind, "size": " ".join(f"{s:.6f}" for s in size),
             "pos": " ".join(f"{p:.6f}" for p in pos), "rgba": " ".join(str(c) for c in rgba)}
    if not collide:
        attrs.update({"contype": "0", "conaffinity": "0", "group": "5", "mass": "0"})
    return ET.Element("geom", attrs)


def case_half_extents(module: ModuleSpec) -> tuple[float, float, float]:
    """Return the module case's half-extents (along the terminal axis, across it, up), metres: 10 mm beyond the busbars."""
    along, across, tall = module.busbar_m
    return (module.centre_offset_m + along / 2 + 0.010, across / 2 + 0.010, (module.height_m - tall) / 2)


def module_body(index: int, module: ModuleSpec, bench_top: tuple[float, float, float]) -> ET.Element:
    """Return the fixed body of battery module ``index``: a case with two busbars on top.

    The body frame sits on the bench at the module centre, x along the terminal
    axis; the case fills from the bench to the busbars' base. The busbars'
    facing surfaces are ``separation_m`` apart (2s), so each busbar's centre
    sits at s + half its width from the module centre.
    """
    bx, by, bz = bench_top
    cx, cy = module.center_m
    yaw = math.radians(module.yaw_deg)
    body = ET.Element("body", {
        "name": f"twoterm_module{index}",
        "pos": f"{bx + cx:.6f} {by + cy:.6f} {bz:.6f}",
        "quat": f"{math.cos(yaw / 2):.8f} 0 0 {math.sin(yaw / 2):.8f}",
    })
    along, across, tall = module.busbar_m
    r = module.centre_offset_m
    case_h = module.height_m - tall
    case_half = case_half_extents(module)
    body.append(_geom(f"twoterm_module{index}_case", "box", case_half, (0, 0, case_h / 2), (0.2, 0.25, 0.3, 1)))
    zc = case_h + tall / 2
    for j, (x, rgba) in enumerate(((-r, (0.8, 0.1, 0.1, 1)), (r, (0.1, 0.1, 0.1, 1)))):
        body.append(_geom(f"twoterm_module{index}_busbar{j}", "box", (along / 2, across / 2, tall / 2), (x, 0, zc), rgba))
    for region in REGIONS.values():
        body.append(region.build(region.geom_name(index), module, zc))
    return body


def place_marker(xy: tuple[float, float], radius: float, bench_top: tuple[float, float, float]) -> ET.Element:
    """Return a visual-only disc marking the place target."""
    bx, by, bz = bench_top
    marker = _geom("twoterm_place", "cylinder", (radius, 0.0005), (bx + xy[0], by + xy[1], bz + 0.0005), (0.1, 0.7, 0.2, 0.5), collide=False)
    marker.set("group", "1")  # visible in renders, still non-colliding
    return marker
