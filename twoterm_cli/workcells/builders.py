"""MJCF builders for the workcell parts. They build models and never step physics.

Names are a contract with the environment and the geometry provider:
``twoterm_module{m}`` (a fixed body), its geoms ``..._case``,
``..._busbar0`` / ``..._busbar1`` (opposite polarity), and the non-colliding
region geoms ``..._midpoint`` (a point-sized sphere) and ``..._gap`` (the box
spanning the gap between the busbars' inner faces); ``twoterm_place`` marks
the place target.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .spec import ModuleSpec


@dataclass(frozen=True)
class PayloadGeometry:
    """Primitive payload dimensions (metres), chosen to match the paper's stated extents."""

    # Carton: half-extent along the terminal axis 18.0 mm edge-on, 34.1 mm across
    # the diagonal, so the other half-width is sqrt(34.1^2 - 18.0^2) = 28.96 mm.
    # Held with the narrow (36 mm) side between the fingers, which close along y.
    carton_half: tuple[float, float, float] = (0.02896, 0.0180, 0.050)
    can_radius: float = 0.0330
    can_half_height: float = 0.0600
    # Welded bar: support range 6.0 mm (across) to 55.3 mm (diagonal in the
    # horizontal plane): half-extents 54.97 x 6.0 mm, 6 mm thick.
    bar_half: tuple[float, float, float] = (0.05497, 0.0060, 0.0060)
    bowl_outer: float = 0.0600
    bowl_inner: float = 0.0520
    bowl_height: float = 0.0450


PAYLOAD_GEOMETRY = PayloadGeometry()


def payload_object(kind: str, name: str = "payload"):
    """Return the robosuite object for a payload kind (a free body; 'bar' is built by :func:`welded_bar`)."""
    from robosuite.models.objects import BoxObject, BreadObject, CerealObject, CylinderObject, HollowCylinderObject, MilkObject

    g = PAYLOAD_GEOMETRY
    if kind == "carton":
        return BoxObject(name=name, size=list(g.carton_half), rgba=[0.95, 0.95, 0.9, 1], density=150, friction=[1.5, 0.01, 0.001])
    if kind == "can":
        return CylinderObject(name=name, size=[g.can_radius, g.can_half_height], rgba=[0.7, 0.1, 0.1, 1], density=150, friction=[1.5, 0.01, 0.001])
    if kind == "bowl":
        return HollowCylinderObject(name=name, outer_radius=g.bowl_outer, inner_radius=g.bowl_inner, height=g.bowl_height / 2,
                                    ngeoms=12, rgba=[0.3, 0.5, 0.8, 1], density=100, friction=(2.0, 0.01, 0.001))
    if kind == "milk":
        return MilkObject(name=name)
    if kind == "bread":
        return BreadObject(name=name)
    if kind == "cereal":
        return CerealObject(name=name)
    raise ValueError(f"unknown payload kind {kind!r}")


def welded_bar(name: str = "payload", drop_m: float = 0.03) -> ET.Element:
    """Return a rigid bar geom to weld below the wrist (child of the gripper's eef body)."""
    hx, hy, hz = PAYLOAD_GEOMETRY.bar_half
    # The eef frame's z axis points from the wrist toward the fingertips.
    return ET.Element("geom", {
        "name": f"{name}_bar", "type": "box", "size": f"{hx} {hy} {hz}", "pos": f"0 0 {drop_m + hz}",
        "rgba": "0.6 0.6 0.65 1", "density": "200", "contype": "1", "conaffinity": "1", "group": "0",
    })


def _geom(name: str, kind: str, size, pos, rgba, collide: bool = True) -> ET.Element:
    attrs = {"name": name, "type": kind, "size": " ".join(f"{s:.6f}" for s in size),
             "pos": " ".join(f"{p:.6f}" for p in pos), "rgba": " ".join(str(c) for c in rgba)}
    if not collide:
        attrs.update({"contype": "0", "conaffinity": "0", "group": "5", "mass": "0"})
    return ET.Element("geom", attrs)


def module_body(index: int, module: ModuleSpec, bench_top: tuple[float, float, float]) -> ET.Element:
    """Return the fixed body of battery module ``index``: a case with two busbars on top.

    The body frame sits on the bench at the module centre, x along the terminal
    axis; the case fills from the bench to the busbars' base.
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
    s = module.half_separation_m
    case_h = module.height_m - tall
    case_half = (s + along / 2 + 0.010, across / 2 + 0.010, case_h / 2)
    body.append(_geom(f"twoterm_module{index}_case", "box", case_half, (0, 0, case_h / 2), (0.2, 0.25, 0.3, 1)))
    zc = case_h + tall / 2
    for j, (x, rgba) in enumerate(((-s, (0.8, 0.1, 0.1, 1)), (s, (0.1, 0.1, 0.1, 1)))):
        body.append(_geom(f"twoterm_module{index}_busbar{j}", "box", (along / 2, across / 2, tall / 2), (x, 0, zc), rgba))
    body.append(_geom(f"twoterm_module{index}_midpoint", "sphere", (0.0005,), (0, 0, zc), (0, 1, 0, 0), collide=False))
    gap_half = max(s - along / 2, 1e-4)
    body.append(_geom(f"twoterm_module{index}_gap", "box", (gap_half, across / 2, tall / 2), (0, 0, zc), (1, 1, 0, 0), collide=False))
    return body


def place_marker(xy: tuple[float, float], radius: float, bench_top: tuple[float, float, float]) -> ET.Element:
    """Return a visual-only disc marking the place target."""
    bx, by, bz = bench_top
    marker = _geom("twoterm_place", "cylinder", (radius, 0.0005), (bx + xy[0], by + xy[1], bz + 0.0005), (0.1, 0.7, 0.2, 0.5), collide=False)
    marker.set("group", "1")  # visible in renders, still non-colliding
    return marker
