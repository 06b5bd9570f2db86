"""Results store: SQLite (or any SQLAlchemy URL) through SQLAlchemy, versioned by Alembic.

The names below load on first use (PEP 562), so that importing one light
submodule (:mod:`.readonly` for ``twoterm sql``) does not load the ORM models
and the writer: see docs/architecture.md, "Light commands".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__all__ = [
    "Arm", "Base", "Episode", "EpisodeRecord", "ForeignDatabase", "PredicateActivation", "Run", "SchemaOutdated", "SchemaUnknown", "Step",
    "StepClearance", "Store", "StoreError", "database_url", "open_engine", "open_store",
]

if TYPE_CHECKING:
    from ..rollout.records import EpisodeRecord
    from .engine import ForeignDatabase, SchemaOutdated, SchemaUnknown, StoreError, database_url, open_engine
    from .models import Arm, Base, Episode, PredicateActivation, Run, Step, StepClearance
    from .store import Store, open_store


def __getattr__(name: str):
    if name in ("ForeignDatabase", "SchemaOutdated", "SchemaUnknown", "StoreError", "database_url", "open_engine"):
        from . import engine as module
    elif name in ("Arm", "Base", "Episode", "PredicateActivation", "Run", "Step", "StepClearance"):
        from . import models as module
    elif name == "EpisodeRecord":
        from ..rollout import records as module
    elif name in ("Store", "open_store"):
        from . import store as module
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
