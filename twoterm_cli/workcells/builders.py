"""MJCF builders for the workcell parts. They build models and never step physics.

Names are a contract with the environment and the geometry provider:
``twoterm_module{m}`` (a fixed body), its geoms ``..._case``,
``..._busbar0`` / ``..._busbar1`` (opposite polarity), and one
non-colliding geom per region kind in :data:`~twoterm_cli.filter.regions.REGION_KINDS` (``..._midpoint``, a
point-sized sphere; ``..._gap``, the box spanning the gap between the
busbars' facing surfaces); ``twoterm_place`` marks the place target.
A region kind is declared once, in :mod:`twoterm_cli.filter.regions`, as a
shape in the module's frame; :func:`region_geom` writes any kind's geom, and
the environment, the MuJoCo provider and the bias wrapper handle every kind alike.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Callable

import numpy as np

from ..filter.regions import REGION_KINDS, RegionKind, TerminalPair
from .derived import case_half_extents  # defined there: workcells show reads it without numpy
from .payloads import PAYLOAD_KINDS, welded_bar
from .spec import ModuleSpec

__all__ = ["module_body", "module_terminals", "region_geom", "region_references", "payload_object", "place_marker", "welded_bar"]


def payload_object(kind: str, name: str = "payload"):
    """Return the robosuite object for a free-body payload kind (the welded bar is :func:`welded_bar`)."""
    k = PAYLOAD_KINDS.get(kind)
    if k is None or k.build is None:
        raise ValueError(f"payload kind {kind!r} is not a free body")
    return k.build(name)


def module_terminals(module: ModuleSpec) -> TerminalPair:
    """Return the module's busbars as boxes in its body's frame (x along the terminal axis, z up from the bench)."""
    along, across, tall = module.busbar_m
    r = module.centre_offset_m
    zc = module.height_m - tall + tall / 2  # the busbars' centre height: on the case, which fills up to their base
    half = (along / 2, across / 2, tall / 2)
    return TerminalPair(np.array([(-r, 0.0, zc), (r, 0.0, zc)]), np.array([half, half]))


def region_geom(kind: RegionKind, index: int, module: ModuleSpec) -> ET.Element:
    """Return the non-colliding geom of region ``kind`` for module ``index``, in the module body's frame."""
    g = kind.shape(module_terminals(module)).mujoco()
    return _geom(kind.geom_name(index), g.type, g.size, g.pos, kind.rgba, collide=False, fromto=g.fromto)


def region_references(name2id: Callable[[str], int], modules) -> tuple[dict[str, list[int]], dict[str, np.ndarray]]:
    """Return every region kind's geom ids (one per module) and the radius to add back to its distances.

    The second mapping holds, per kind whose geoms are thicker than the
    region (a point drawn as a small sphere), the (M,) radius the MuJoCo
    provider adds to each distance; other kinds are absent.
    """
    ids = {name: [name2id(kind.geom_name(i)) for i in range(len(modules))] for name, kind in REGION_KINDS.items()}
    added = {}
    for name, kind in REGION_KINDS.items():
        r = np.array([kind.shape(module_terminals(m)).mujoco().added_radius for m in modules], dtype=float)
        if r.any():
            added[name] = r
    return ids, added


def _geom(name: str, kind: str, size, pos, rgba, collide: bool = True, fromto=None) -> ET.Element:
    attrs = {"name": name, "type": kind, "size": " ".join(f"{s:.6f}" for s in size)}
    if pos is not None:
        attrs["pos"] = " ".join(f"{p:.6f}" for p in pos)
    if fromto is not None:  # a capsule between two points: MuJoCo orients it along them
        attrs["fromto"] = " ".join(f"{p:.6f}" for p in fromto)
    attrs["rgba"] = " ".join(str(c) for c in rgba)
    if not collide:
        attrs.update({"contype": "0", "conaffinity": "0", "group": "5", "mass": "0"})
    return ET.Element("geom", attrs)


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
    case_h = module.height_m - module.busbar_m[2]
    case_half = case_half_extents(module)
    body.append(_geom(f"twoterm_module{index}_case", "box", case_half, (0, 0, case_h / 2), (0.2, 0.25, 0.3, 1)))
    pair = module_terminals(module)
    for j, rgba in enumerate(((0.8, 0.1, 0.1, 1), (0.1, 0.1, 0.1, 1))):
        body.append(_geom(f"twoterm_module{index}_busbar{j}", "box", pair.halves[j], pair.centers[j], rgba))
    for kind in REGION_KINDS.values():
        body.append(region_geom(kind, index, module))
    return body


def place_marker(xy: tuple[float, float], radius: float, bench_top: tuple[float, float, float]) -> ET.Element:
    """Return a visual-only disc marking the place target."""
    bx, by, bz = bench_top
    marker = _geom("twoterm_place", "cylinder", (radius, 0.0005), (bx + xy[0], by + xy[1], bz + 0.0005), (0.1, 0.7, 0.2, 0.5), collide=False)
    marker.set("group", "1")  # visible in renders, still non-colliding
    return marker
