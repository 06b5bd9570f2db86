"""The geometry-query protocol: what the filter asks of its world.

The filter never sees a simulator. It asks a *geometry* object for clearances
of the carried payload, displaced by a batch of offsets with its orientation
unchanged, to named kinds of region. A MuJoCo provider answers with
``mj_geomDistance`` on forecast poses; a perception system can answer from
estimated boxes or meshes; :class:`twoterm_cli.filter.boxes.BoxWorld` answers
analytically for axis-aligned boxes.

Conventions (all providers):

- ``offsets`` has shape (K, 3): payload displacements in metres, world frame,
  relative to the payload's current pose. Offset zero is the current state.
- Clearances are signed distances in metres between payload geometry and the
  region; <= 0 means touching or penetrating. Providers may clamp large
  values at a query range; a clamped value must still exceed every margin in use.
- ``terminal_clearances`` -> (K, M, 2): module m's two terminals (busbars).
- ``midpoint_clearances`` -> (K, M): distance to the point midway between a
  module's terminal centres (the midpoint keep-out baseline).
- ``gap_clearances`` -> (K, M): distance to a box spanning the gap between a
  module's terminals (the gap-box baseline).
- ``contact`` -> (K,) bool: whether the displaced payload touches any object
  other than the gripper holding it (the contact-monitor baseline).

Each clearance entry returned counts as one distance query, and each entry of
``contact`` as one contact query; the runtime filter reports the total per
control step.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

#: Names of the queries a predicate may ask for, mapped to protocol methods.
QUERIES = {
    "terminals": "terminal_clearances",
    "midpoints": "midpoint_clearances",
    "gaps": "gap_clearances",
    "contact": "contact",
}


@runtime_checkable
class Geometry(Protocol):
    """A world the filter can query; see the module docstring for shapes and units."""

    @property
    def n_modules(self) -> int:
        """Number of battery modules (terminal pairs) in the world."""
        ...

    def terminal_clearances(self, offsets: np.ndarray) -> np.ndarray:
        """Return (K, M, 2) clearances in metres from the displaced payload to each terminal."""
        ...

    def midpoint_clearances(self, offsets: np.ndarray) -> np.ndarray:
        """Return (K, M) clearances in metres from the displaced payload to each pair's midpoint."""
        ...

    def gap_clearances(self, offsets: np.ndarray) -> np.ndarray:
        """Return (K, M) clearances in metres from the displaced payload to each inter-terminal gap box."""
        ...

    def contact(self, offsets: np.ndarray) -> np.ndarray:
        """Return (K,) booleans: the displaced payload touches something other than the gripper."""
        ...


def measure(geometry: Geometry, query: str, offsets: np.ndarray) -> np.ndarray:
    """Return the values of ``query`` for offsets (C, H, 3), shaped (C, H, ...)."""
    c, h, _ = offsets.shape
    flat = offsets.reshape(c * h, 3)
    values = np.asarray(getattr(geometry, QUERIES[query])(flat))
    return values.reshape((c, h) + values.shape[1:])
