"""An analytic geometry provider for axis-aligned boxes.

It implements the geometry-query protocol exactly (signed box-box distance),
so it serves as the reference in tests and benchmarks, and as a provider for
a perception system that reports the payload and busbars as boxes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import CONTACT, TERMINALS
from .regions import REGION_KINDS, box_sdf, module_frame


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: centre (3,) and half-extents (3,), metres."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        h = np.asarray(self.half, dtype=float)
        if c.shape != (3,) or h.shape != (3,) or not np.isfinite(c).all() or not np.isfinite(h).all():
            raise ValueError(f"box centre and half-extents must be finite 3-vectors, got {self.center!r}, {self.half!r}")
        if (h < 0).any():
            raise ValueError(f"box half-extents must be >= 0, got {self.half!r}")


def box_distance(centers: np.ndarray, half: np.ndarray, other_center: np.ndarray, other_half: np.ndarray) -> np.ndarray:
    """Return (K,) signed distances (metres) from boxes at ``centers`` (K, 3) to one other box.

    Positive: Euclidean gap. Negative: penetration depth along the axis of
    least overlap. Zero half-extents make the other box a point.
    """
    return box_sdf(centers - other_center, half + other_half)


@dataclass
class BoxWorld:
    """A payload box, battery modules as pairs of terminal boxes, and other obstacles.

    ``modules[m]`` is module m's two terminals. Each region kind of
    :data:`~.regions.REGION_KINDS` is the kind's shape of the module's
    terminals, placed in the world from the module's frame (the midpoint is
    a point, the gap the box between the pair's facing surfaces). Contact
    is a clearance <= 0 to any terminal or obstacle.
    """

    payload: Box
    modules: list[tuple[Box, Box]]
    obstacles: list[Box] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.modules:
            raise ValueError("BoxWorld needs at least one module")
        self._pc = np.asarray(self.payload.center, dtype=float)
        self._ph = np.asarray(self.payload.half, dtype=float)
        self._terms = [
            [(np.asarray(t.center, float), np.asarray(t.half, float)) for t in pair] for pair in self.modules
        ]
        frames = [module_frame(a, b) for a, b in self._terms]
        self._regions = {name: [kind.shape(pair).moved(origin, rot) for origin, rot, pair in frames]
                         for name, kind in REGION_KINDS.items()}
        self._obst = [(np.asarray(o.center, float), np.asarray(o.half, float)) for o in self.obstacles]

    @property
    def n_modules(self) -> int:
        return len(self.modules)

    def _centers(self, offsets: np.ndarray) -> np.ndarray:
        return self._pc[None, :] + np.asarray(offsets, dtype=float).reshape(-1, 3)

    def terminal_clearances(self, offsets: np.ndarray) -> np.ndarray:
        """Return (K, M, 2) signed distances of the displaced payload to every terminal."""
        c = self._centers(offsets)
        out = np.empty((c.shape[0], len(self._terms), 2))
        for m, pair in enumerate(self._terms):
            for j, (tc, th) in enumerate(pair):
                out[:, m, j] = box_distance(c, self._ph, tc, th)
        return out

    def clearances(self, query: str, offsets: np.ndarray) -> np.ndarray:
        if query == TERMINALS:
            return self.terminal_clearances(offsets)
        c = self._centers(offsets)
        if query == CONTACT:
            touching = self.terminal_clearances(offsets).reshape(c.shape[0], -1).min(axis=1) <= 0.0
            for oc, oh in self._obst:
                touching |= box_distance(c, self._ph, oc, oh) <= 0.0
            return touching
        if query not in self._regions:
            raise ValueError(f"BoxWorld has no region {query!r}; it has {', '.join(sorted(self._regions))}")
        return np.stack([shape.distance_from_box(c, self._ph) for shape in self._regions[query]], axis=1)
