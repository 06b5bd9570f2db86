"""The payload kinds: what each carried object is, how it is built, where it rests, where it is held.

One entry per kind; the spec validates names against it, the builders build
from it and the environment reads its rest height and grasp point from it.
Building imports robosuite lazily, so listing kinds stays simulator-free.
Dimensions are metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

#: Carton: half-extent along the terminal axis 18.0 mm edge-on, 34.1 mm across
#: the diagonal (the paper's carton), so the other half-width is
#: sqrt(34.1^2 - 18.0^2) = 28.96 mm. Held with the narrow (36 mm) side between
#: the fingers, which close along y.
CARTON_HALF = (0.02896, 0.0180, 0.050)
CAN_RADIUS, CAN_HALF_HEIGHT = 0.0330, 0.0600
#: Welded bar: support range 6.0 mm (across) to 55.3 mm (diagonal in the
#: horizontal plane): half-extents 54.97 x 6.0 mm, 6 mm thick.
BAR_HALF = (0.05497, 0.0060, 0.0060)
BAR_DROP = 0.03  # below the wrist's end-effector frame
BOWL_OUTER, BOWL_INNER, BOWL_HEIGHT = 0.0600, 0.0520, 0.0450


@dataclass(frozen=True)
class PayloadKind:
    """One kind of carried object."""

    name: str
    description: str
    build: Callable[[str], object] | None  # robosuite object for a free body; None for the welded bar
    rest_half_height: float | None = None  # centre above the bench at rest; None: measured on the built geometry
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # where the fingers close, from the centre
    welded: bool = False  # a geom of the end-effector body, carried from the start


def _carton(name: str):
    from robosuite.models.objects import BoxObject

    return BoxObject(name=name, size=list(CARTON_HALF), rgba=[0.95, 0.95, 0.9, 1], density=150, friction=[1.5, 0.01, 0.001])


def _can(name: str):
    from robosuite.models.objects import CylinderObject

    return CylinderObject(name=name, size=[CAN_RADIUS, CAN_HALF_HEIGHT], rgba=[0.7, 0.1, 0.1, 1], density=150,
                          friction=[1.5, 0.01, 0.001])


def _bowl(name: str):
    from robosuite.models.objects import HollowCylinderObject

    return HollowCylinderObject(name=name, outer_radius=BOWL_OUTER, inner_radius=BOWL_INNER, height=BOWL_HEIGHT / 2,
                                ngeoms=12, rgba=[0.3, 0.5, 0.8, 1], density=100, friction=(2.0, 0.01, 0.001))


def _xml(cls_name: str) -> Callable[[str], object]:
    def build(name: str):
        import robosuite.models.objects as objects

        return getattr(objects, cls_name)(name=name)

    return build


PAYLOAD_KINDS: dict[str, PayloadKind] = {k.name: k for k in (
    PayloadKind("carton", "box 57.9 x 36.0 x 100 mm, held across its 36 mm side (the paper's carton)", _carton,
                rest_half_height=CARTON_HALF[2]),
    PayloadKind("can", "cylinder, radius 33 mm, 120 mm tall", _can, rest_half_height=CAN_HALF_HEIGHT),
    PayloadKind("bar", "box 109.9 x 12 x 12 mm welded below the wrist (support range 6.0-55.3 mm)", None,
                rest_half_height=BAR_HALF[2], welded=True),
    PayloadKind("bowl", "ring of 12 boxes, radius 52-60 mm, 45 mm tall, grasped at its rim", _bowl,
                rest_half_height=BOWL_HEIGHT / 2,
                grasp_offset=(0.0, 0.5 * (BOWL_OUTER + BOWL_INNER), 0.5 * BOWL_HEIGHT - 0.012)),
    PayloadKind("milk", "robosuite's milk carton mesh", _xml("MilkObject")),
    PayloadKind("bread", "robosuite's bread loaf mesh", _xml("BreadObject")),
    PayloadKind("cereal", "robosuite's cereal box mesh", _xml("CerealObject")),
    PayloadKind("soda_can", "robosuite's soda can mesh", _xml("CanObject")),
    PayloadKind("bottle", "robosuite's bottle mesh", _xml("BottleObject")),
    PayloadKind("lemon", "robosuite's lemon mesh", _xml("LemonObject")),
)}


def welded_bar(name: str = "payload"):
    """Return the rigid bar geom (an MJCF element) to weld below the wrist, as a child of the eef body."""
    import xml.etree.ElementTree as ET

    hx, hy, hz = BAR_HALF
    # The eef frame's z axis points from the wrist toward the fingertips.
    return ET.Element("geom", {
        "name": f"{name}_bar", "type": "box", "size": f"{hx} {hy} {hz}", "pos": f"0 0 {BAR_DROP + hz}",
        "rgba": "0.6 0.6 0.65 1", "density": "200", "contype": "1", "conaffinity": "1", "group": "0",
    })


def box_corners(half) -> list[tuple[float, float, float]]:
    """Return the 8 corners of a box with half-sizes ``half``, in its own frame (plain floats)."""
    hx, hy, hz = half
    return [(sx * hx, sy * hy, sz * hz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]


def box_points(half) -> "np.ndarray":
    """Return the 8 corners (8, 3) of a box with half-sizes ``half``, in its own frame."""
    import numpy as np

    return np.array(box_corners(half), dtype=float)


def rim_points(rx: float, ry: float, hz: float) -> list[tuple[float, float, float]]:
    """Return the 144 points on the two rims (z = -hz, +hz) of an elliptic cylinder, every 5 degrees (plain floats)."""
    a = [2 * math.pi * k / 72 for k in range(72)]
    return [(rx * math.cos(t), ry * math.sin(t), z) for z in (-hz, hz) for t in a]


def ring_points(rx: float, ry: float, hz: float) -> "np.ndarray":
    """Return points (144, 3) on the two rims (z = -hz, +hz) of an elliptic cylinder, every 5 degrees."""
    import numpy as np

    return np.array(rim_points(rx, ry, hz), dtype=float)


#: The bowl's box count (robosuite's HollowCylinderObject ngeoms, in _bowl above).
BOWL_BOXES = 12


def _bowl_points() -> list[tuple[float, float, float]]:
    # robosuite's HollowCylinderObject: box i sits at angle pi - 2 pi i / n on the circle of
    # radius int_r, its x axis radial, half-sizes (radial, tangential, height).
    n = BOWL_BOXES
    width = BOWL_OUTER * math.sin(math.pi / n)
    depth = (BOWL_OUTER - BOWL_INNER) * math.cos(math.pi / n) / 2.0
    int_r = BOWL_INNER * math.cos(math.pi / n) + depth
    corners = box_corners((depth, width, BOWL_HEIGHT / 2))
    pts = []
    for i in range(n):
        a = math.pi - i * 2.0 * math.pi / n
        c, s = math.cos(a), math.sin(a)
        pts += [(int_r * c + c * x - s * y, int_r * s + s * x + c * y, z) for x, y, z in corners]
    return pts


def frame_points(kind: str) -> list[tuple[float, float, float]] | None:
    """Return points (x, y, z) spanning payload ``kind``'s collision shape in its own frame, or None for a mesh.

    The same points :meth:`Workcell.payload_half_extents` reads from the built
    model (box corners, rims every 5 degrees), here from the dimensions above
    in plain floats, so ``twoterm workcells show`` needs neither a simulator
    nor numpy for these kinds (tests/test_light_commands.py checks they
    agree). Mesh payloads (milk, bread, ...) have their vertices only in the
    built model: None.
    """
    if kind in ("carton", "bar"):
        return box_corners(CARTON_HALF if kind == "carton" else BAR_HALF)
    if kind == "can":
        return rim_points(CAN_RADIUS, CAN_RADIUS, CAN_HALF_HEIGHT)
    if kind == "bowl":
        return _bowl_points()
    return None


def _hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Return the convex hull's vertices of planar points (Andrew's monotone chain), or the one distinct point."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def half(seq):
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return half(pts) + half(reversed(pts))


def half_extent_range(points_xy, step_deg: float = 0.1) -> tuple[float, float]:
    """Return (min, max) over yaw of the half-extent (metres) of planar points along a rotating axis.

    ``points_xy``: (N, 2) points of the payload's collision geometry in the
    horizontal plane (an array or pairs). The half-extent along an axis is half
    the width of the points' projection on it; yaw is sampled every
    ``step_deg`` over 180 degrees. Plain Python (``workcells show`` imports no
    numpy): a projection's extremes lie on the convex hull, so only its
    vertices are projected.
    """
    hull = _hull([(float(x), float(y)) for x, y in points_xy])
    widths = []
    for i in range(math.ceil(180.0 / step_deg)):  # the yaws np.arange(0, 180, step_deg) gives
        a = math.radians(i * step_deg)
        c, s = math.cos(a), math.sin(a)
        proj = [x * c + y * s for x, y in hull]
        widths.append(0.5 * (max(proj) - min(proj)))
    return min(widths), max(widths)
