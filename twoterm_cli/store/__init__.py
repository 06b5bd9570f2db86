"""Results store: SQLite (or any SQLAlchemy URL) through SQLAlchemy, versioned by Alembic."""

from .engine import ForeignDatabase, SchemaOutdated, SchemaUnknown, StoreError, database_url, open_engine
from .models import Arm, Base, Episode, PredicateActivation, Run, Step, StepClearance
from ..records import EpisodeRecord
from .store import Store, open_store

__all__ = [
    "Arm", "Base", "Episode", "EpisodeRecord", "ForeignDatabase", "PredicateActivation", "Run", "SchemaOutdated", "SchemaUnknown", "Step",
    "StepClearance", "Store", "StoreError", "database_url", "open_engine", "open_store",
]
