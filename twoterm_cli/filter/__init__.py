"""Runtime-filter core: predicates, forecast, fallbacks and the filter itself.

Pure numpy; imports no simulator. The world is reached only through the
geometry-query protocol in :mod:`twoterm_cli.filter.geometry`.

Every registered predicate and fallback class is exported under its class
name from the registry (so a new kind is importable from here without an
edit to this file).
"""

from . import registry as _registry
from .boxes import Box, BoxWorld, box_distance
from .fallbacks import (
    FallbackBase,
    FallbackRecord,
    barrier_projection,
    escape_direction,
    hold,
    retreat,
    sampled_search,
)
from .forecast import displacements
from .geometry import CONTACT, TERMINALS, Geometry
from .params import Declared, Param, param
from .predicates import Predicate
from .runtime import Decision, RuntimeFilter

_KINDS = {e.cls.__name__: e.cls for e in [*_registry.PREDICATES.values(), *_registry.FALLBACKS.values()]}
globals().update(_KINDS)

__all__ = [
    "Box", "BoxWorld", "CONTACT", "Decision", "Declared", "FallbackBase", "FallbackRecord", "Geometry", "Param",
    "Predicate", "RuntimeFilter", "TERMINALS", "barrier_projection", "box_distance", "displacements",
    "escape_direction", "hold", "param", "retreat", "sampled_search", *sorted(_KINDS),
]
