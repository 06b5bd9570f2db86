"""Runtime-filter core: predicates, forecast, fallbacks and the filter itself.

Pure numpy; imports no simulator. The world is reached only through the
geometry-query protocol in :mod:`twoterm_cli.filter.geometry`.
"""

from .boxes import Box, BoxWorld, box_distance
from .fallbacks import (
    BarrierProjection,
    FallbackRecord,
    Hold,
    Retreat,
    SampledSearch,
    barrier_projection,
    escape_direction,
    hold,
    retreat,
    sampled_search,
)
from .forecast import displacements
from .geometry import CONTACT, TERMINALS, Geometry
from .predicates import (
    Composite,
    Conjunctive,
    ContactMonitor,
    GapBox,
    MidpointKeepOut,
    Predicate,
    SingleTerminal,
    TwoSite,
)
from .runtime import Decision, RuntimeFilter

__all__ = [
    "BarrierProjection", "Box", "BoxWorld", "Composite", "Conjunctive", "ContactMonitor",
    "Decision", "FallbackRecord", "GapBox", "Geometry", "Hold", "MidpointKeepOut", "Predicate",
    "CONTACT", "TERMINALS", "Retreat", "RuntimeFilter", "SampledSearch", "SingleTerminal", "TwoSite",
    "barrier_projection", "box_distance", "displacements", "escape_direction", "hold",
    "retreat", "sampled_search",
]
