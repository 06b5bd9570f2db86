"""The geometry-query protocol: what the filter asks of its world.

The filter never sees a simulator. It asks a *geometry* object for
clearances of the carried payload, displaced by a batch of offsets with its
orientation unchanged, to one named kind of region. A MuJoCo provider
answers with ``mj_geomDistance`` on forecast poses; a perception system can
answer from estimated boxes or meshes; :class:`twoterm_cli.filter.boxes.BoxWorld`
answers analytically for axis-aligned boxes.

One method, ``clearances(query, offsets)``, keyed by the query's name:

- ``offsets`` has shape (K, 3): payload displacements in metres, world frame,
  relative to the payload's current pose. Offset zero is the current state.
- ``"terminals"`` -> (K, M, 2): signed distance to module m's two terminals.
- ``"contact"`` -> (K,) bool: whether the displaced payload touches any
  object other than the gripper holding it (the contact-monitor baseline).
- any other name is a *region kind* -> (K, M): signed distance to that
  module's region of this kind. :mod:`.regions` declares ``"midpoints"``
  (the point midway between a pair's terminals) and ``"gaps"`` (the box
  spanning the gap between them); a new baseline adds its own kind there.

Clearances are signed distances in metres; <= 0 means touching or
penetrating. Providers may clamp large values at a query range; a clamped
value must still exceed every margin in use. A provider need only answer the
queries its predicates ask for, and raises ValueError for others. Each
entry returned counts as one query; the runtime filter reports the total per
control step.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

#: The queries whose results are not per-module region distances.
TERMINALS, CONTACT = "terminals", "contact"


@runtime_checkable
class Geometry(Protocol):
    """A world the filter can query; see the module docstring for shapes and units."""

    @property
    def n_modules(self) -> int:
        """Number of battery modules (terminal pairs) in the world."""
        ...

    def clearances(self, query: str, offsets: np.ndarray) -> np.ndarray:
        """Return the values of ``query`` for the payload displaced by each of ``offsets`` (K, 3)."""
        ...
