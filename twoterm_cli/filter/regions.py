"""Region kinds: one declaration each, carrying the analytic distance and the MuJoCo geometry together.

A region kind is what a region keep-out predicate measures to (its
``query``). It is declared once, with :func:`register_region`, as a function
from a module's terminal pair to a :class:`Shape`, both in the **module's
frame**: x along the terminal axis from terminal 0 to terminal 1, z up,
y = z x x. A shape is a convex core (a point, a segment or a box) grown by a
radius. Everything else is derived from that one shape by shared code:

- the analytic signed distance from an axis-aligned payload box
  (:meth:`Shape.distance_from_box`, used by :class:`~.boxes.BoxWorld`);
- the shape placed in another frame (:meth:`Shape.moved`): the box world
  turns it from the module's frame to the world's, the MuJoCo builder leaves
  it in the module body's frame, whose pose carries the module's yaw;
- the MuJoCo geom that stands for it (:meth:`Shape.mujoco`: geom type, size,
  position, and ``fromto`` for a segment, so a capsule lies along its own
  segment whatever MuJoCo's capsule axis is), and the radius that geom has
  and the region has not (a point is drawn as a 0.5 mm sphere), which the
  MuJoCo provider adds back to every distance to it.

So a new kind states only where its region is relative to the terminals;
orientation and radius are not its business. It lives in the filter layer as
plain numpy data because the filter's analytic world needs it without a
simulator; ``workcells/builders.py`` turns it into MJCF generically
(docs/architecture.md). ``tests/test_regions.py`` checks, for every
registered kind, that the analytic distance equals MuJoCo's own
``mj_geomDistance`` on the compiled geometry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

#: Radius of the MuJoCo sphere or capsule drawn for a core thinner than it (a point, a bare segment); added back.
MIN_GEOM_RADIUS_M = 0.0005

_CORES = ("point", "segment", "box")


class TerminalPair(NamedTuple):
    """A module's two terminals as boxes in the module's frame: centres (2, 3) and half-extents (2, 3), metres.

    Terminal 0 lies toward -x, terminal 1 toward +x.
    """

    centers: np.ndarray
    halves: np.ndarray

    @property
    def facing(self) -> tuple[float, float]:
        """Return the x of terminal 0's and terminal 1's facing surfaces."""
        return float(self.centers[0, 0] + self.halves[0, 0]), float(self.centers[1, 0] - self.halves[1, 0])


class MujocoGeom(NamedTuple):
    """The MuJoCo geom standing for a shape, in the frame the shape is in (plain data; the builders write it)."""

    type: str  # MJCF geom type
    size: tuple[float, ...]
    pos: tuple[float, float, float] | None  # centre (sphere, box)
    fromto: tuple[float, ...] | None  # segment ends (capsule): MuJoCo orients the capsule along them
    added_radius: float  # the geom's radius beyond the region's, to add back to its distances


@dataclass(frozen=True, eq=False)
class Shape:
    """A convex region: a core (point, segment or box) grown by ``radius``, metres.

    ``points`` is (1, 3) for a point or a box (its centre), (2, 3) for a
    segment's ends; ``half`` the box's half-extents along its frame's axes
    (zeros for the other cores). Build with :meth:`point`, :meth:`segment`
    and :meth:`box`.
    """

    core: str
    points: np.ndarray
    half: np.ndarray
    radius: float = 0.0

    def __post_init__(self) -> None:
        p, h = np.asarray(self.points, dtype=float), np.asarray(self.half, dtype=float)
        n = {"point": 1, "segment": 2, "box": 1}.get(self.core)
        if n is None:
            raise ValueError(f"region core must be one of {', '.join(_CORES)}, got {self.core!r}")
        if p.shape != (n, 3) or h.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(h).all()):
            raise ValueError(f"a {self.core} region needs {n} finite 3-vector(s) and a finite 3-vector half, got {p!r}, {h!r}")
        if (h < 0).any() or (self.core != "box" and h.any()):
            raise ValueError(f"half-extents must be >= 0, and zero but for a box; got {h!r}")
        if not (np.isfinite(self.radius) and self.radius >= 0.0) or (self.core == "box" and self.radius):
            raise ValueError(f"region radius must be finite and >= 0 (and 0 for a box: MuJoCo has no rounded box), got {self.radius!r}")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "half", h)
        object.__setattr__(self, "radius", float(self.radius))

    @classmethod
    def point(cls, p, radius: float = 0.0) -> "Shape":
        """A point, or a ball of ``radius`` around it."""
        return cls("point", np.asarray(p, dtype=float).reshape(1, 3), np.zeros(3), radius)

    @classmethod
    def segment(cls, a, b, radius: float = 0.0) -> "Shape":
        """A segment from ``a`` to ``b``, or a capsule of ``radius`` around it."""
        return cls("segment", np.stack([np.asarray(a, dtype=float), np.asarray(b, dtype=float)]), np.zeros(3), radius)

    @classmethod
    def box(cls, center, half) -> "Shape":
        """A box with these half-extents along its frame's axes."""
        return cls("box", np.asarray(center, dtype=float).reshape(1, 3), np.asarray(half, dtype=float))

    def moved(self, origin: np.ndarray, rotation: np.ndarray) -> "Shape":
        """Return this shape in a parent frame: x_parent = origin + rotation @ x_here.

        A box stays a box aligned with the parent's axes, so for a box the
        rotation must permute and flip the axes only (raise ValueError otherwise).
        """
        r = np.asarray(rotation, dtype=float)
        if self.core == "box" and not (np.isin(r, (-1.0, 0.0, 1.0)).all() and (np.abs(r).sum(axis=0) == 1).all()):
            raise ValueError("a box region can only be moved by a rotation that permutes the axes")
        pts = np.asarray(origin, dtype=float) + self.points @ r.T
        return Shape(self.core, pts, np.abs(r) @ self.half, self.radius)

    def distance_from_box(self, centers: np.ndarray, half: np.ndarray) -> np.ndarray:
        """Return (K,) signed distances from axis-aligned boxes at ``centers`` (K, 3) with ``half`` (3,) to this shape.

        Same frame for both. Positive: the Euclidean gap; negative: the
        penetration depth of the core into the box, less the radius.
        """
        c = np.asarray(centers, dtype=float).reshape(-1, 3)
        h = np.asarray(half, dtype=float)
        if self.core == "segment":
            core = _segment_box_distance(c, h, self.points[0], self.points[1])
        else:
            core = box_sdf(c - self.points[0], h + self.half)
        return core - self.radius

    def mujoco(self) -> MujocoGeom:
        """Return the MuJoCo geom that stands for this shape, and the radius to add back to its distances."""
        geom_r = max(self.radius, MIN_GEOM_RADIUS_M)
        added = geom_r - self.radius if self.core != "box" else 0.0
        if self.core == "box":
            return MujocoGeom("box", tuple(self.half), tuple(self.points[0]), None, 0.0)
        if self.core == "point":
            return MujocoGeom("sphere", (geom_r,), tuple(self.points[0]), None, added)
        return MujocoGeom("capsule", (geom_r,), None, tuple(self.points.ravel()), added)


def box_sdf(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Return (K,) signed distances of points ``q`` (K, 3), relative to a box's centre, to a box of ``half`` (3,).

    Outside: the Euclidean gap; inside: minus the depth along the axis of least overlap.
    """
    gap = np.abs(q) - half
    outside = np.linalg.norm(np.maximum(gap, 0.0), axis=1)
    inside = gap.max(axis=1)
    return np.where(inside > 0.0, outside, inside)


#: Golden-section steps for the segment's closest point: 0.618^90 of the segment's length, below float precision.
_GOLDEN_STEPS = 90


def _segment_box_distance(c: np.ndarray, half: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # The signed distance to a box is convex, so along the segment it has one minimum: golden-section search for it.
    lo, hi = np.zeros(len(c)), np.ones(len(c))
    g = (np.sqrt(5.0) - 1.0) / 2.0
    d = b - a

    def f(t):
        return box_sdf(a + t[:, None] * d - c, half)

    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(_GOLDEN_STEPS):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + g * (hi - lo))
        x1n = np.where(left, hi - g * (hi - lo), x2)
        x1, x2 = x1n, x2n
        fn = f(np.where(left, x1, x2))
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
    ends = np.minimum(f(np.zeros(len(c))), f(np.ones(len(c))))
    return np.minimum(np.minimum(f1, f2), ends)


@dataclass(frozen=True)
class RegionKind:
    """A registered region kind: the query name predicates ask for, the geom-name suffix, the shape, the colour."""

    name: str  # the query key ("midpoints")
    suffix: str  # MuJoCo geom name: twoterm_module{m}_{suffix}
    shape: Callable[[TerminalPair], Shape]
    rgba: tuple[float, ...] = (1, 1, 0, 0)  # invisible by default; the geom is never collided with

    def geom_name(self, index: int) -> str:
        return f"twoterm_module{index}_{self.suffix}"


#: Region kinds by query name, in declaration order (the order their geoms are built).
REGION_KINDS: dict[str, RegionKind] = {}


def register_region(name: str, suffix: str, rgba: tuple[float, ...] = (1, 1, 0, 0)):
    """Decorator: register ``shape(pair) -> Shape`` as region kind ``name`` (its geoms named ``..._{suffix}``)."""

    def deco(fn: Callable[[TerminalPair], Shape]) -> Callable[[TerminalPair], Shape]:
        if name in REGION_KINDS:
            raise ValueError(f"region kind {name!r} is declared twice")
        REGION_KINDS[name] = RegionKind(name, suffix, fn, tuple(rgba))
        return fn

    return deco


def module_frame(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, TerminalPair]:
    """Return (origin, rotation, pair): the module frame of two axis-aligned world terminal boxes (centre, half).

    The origin is midway between the centres; x points from ``a`` to ``b``
    along their dominant axis; z is world z (world x if the pair is stacked).
    """
    delta = np.asarray(b[0], float) - np.asarray(a[0], float)
    axis = int(np.argmax(np.abs(delta)))
    x = np.zeros(3)
    x[axis] = 1.0 if delta[axis] >= 0 else -1.0
    z = np.array([0.0, 0.0, 1.0]) if axis != 2 else np.array([1.0, 0.0, 0.0])
    rot = np.column_stack([x, np.cross(z, x), z])
    origin = 0.5 * (np.asarray(a[0], float) + np.asarray(b[0], float))
    centers = np.stack([(np.asarray(t[0], float) - origin) @ rot for t in (a, b)])
    halves = np.stack([np.abs(rot.T) @ np.asarray(t[1], float) for t in (a, b)])
    return origin, rot, TerminalPair(centers, halves)


@register_region("midpoints", "midpoint", rgba=(0, 1, 0, 0))
def midpoint(pair: TerminalPair) -> Shape:
    """The point midway between the two terminals' centres."""
    return Shape.point(0.5 * (pair.centers[0] + pair.centers[1]))


@register_region("gaps", "gap", rgba=(1, 1, 0, 0))
def gap(pair: TerminalPair) -> Shape:
    """The box between the terminals' facing surfaces, as wide and tall as the wider and taller terminal."""
    lo, hi = pair.facing
    center = 0.5 * (pair.centers[0] + pair.centers[1])
    half = np.maximum(pair.halves[0], pair.halves[1])
    center[0] = 0.5 * (lo + hi)
    half[0] = max(0.0, 0.5 * (hi - lo))
    return Shape.box(center, half)
