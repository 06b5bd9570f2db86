"""A slim copy of a results database: runs, arms, episodes and activations, without the per-step rows.

A full study database is large (the paper protocol's is about 2 GB, almost
all of it ``steps`` and ``step_clearances``), too large to publish beside a
report. Its episode-level rows are a few megabytes and hold everything a
reader needs to check their own run against it with ``twoterm compare``:
every episode's outcome, tightest clearances, interventions and counts, each
under its arm's full identity, and the provenance of every run.
``twoterm compare`` sees that one side stores no step rows at all and
compares the step-level tables only where both sides have them (and says so).

The copy keeps every row id, so arm and run ids in the slim file are the
original's, and it is written at this twoterm's schema revision; the source
must be at that revision too (``twoterm db upgrade`` first), so that columns
are copied one to one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select

from ..errors import InputError
from .engine import database_url, display_url, head_revision, open_engine, probe, wrap_db_errors
from .models import Arm, Episode, PredicateActivation, Run

#: Copied, parents first (foreign keys). The step-level tables (steps, step_clearances) are left out.
KEPT = (Run, Arm, Episode, PredicateActivation)
#: The tables a slim copy leaves empty.
LEFT_OUT = ("steps", "step_clearances")
#: Rows inserted per statement: bounded memory on a database of any size.
CHUNK = 5000


@dataclass(frozen=True)
class SlimCopy:
    """What ``slim_copy`` wrote: the target and the rows copied per table."""

    source: str  # masked URL
    target: Path
    rows: dict[str, int]
    bytes: int


def slim_copy(source: str | os.PathLike, target: str | os.PathLike) -> SlimCopy:
    """Write a new SQLite file ``target`` with every row of ``source`` but its step-level tables; return what was copied.

    ``source`` is a path or URL of a twoterm database at this twoterm's
    schema revision (it is only read); ``target`` must not exist (nothing is
    overwritten). Raises InputError for a target that exists or a source at
    another revision, and StoreError for a source that is not a twoterm
    database.
    """
    target = Path(target)
    if target.exists():
        raise InputError(f"{target} exists; a slim copy is written to a new file only")
    if not target.parent.is_dir():
        raise InputError(f"{target.parent} is not a directory")
    url = database_url(source)
    src = open_engine(source, create=False, check=False, readonly=True)
    try:
        found = probe(url)
        if found.revision != head_revision():
            raise InputError(f"{display_url(url)} is at schema revision {found.revision or 'none'}, this twoterm writes "
                             f"{head_revision()}: run `twoterm db upgrade` on it first (a copy needs the same columns)")
        dst = open_engine(target, create=True)
        rows: dict[str, int] = {}
        try:
            with wrap_db_errors(display_url(url)), src.connect() as cs, dst.begin() as cd:
                for model in KEPT:
                    table = model.__table__
                    res = cs.execution_options(stream_results=True, max_row_buffer=CHUNK).execute(
                        select(table).order_by(*table.primary_key.columns))
                    n = 0
                    try:
                        while chunk := res.fetchmany(CHUNK):
                            cd.execute(table.insert(), [r._asdict() for r in chunk])
                            n += len(chunk)
                    finally:
                        res.close()
                    rows[table.name] = n
            with dst.connect() as cd:
                # VACUUM outside a transaction: the file ends at the size of what it holds.
                cd.exec_driver_sql("VACUUM")
                # One self-contained file to publish: no -wal beside it.
                cd.exec_driver_sql("PRAGMA journal_mode=DELETE")
        except BaseException:
            dst.dispose()
            target.unlink(missing_ok=True)
            for suffix in ("-wal", "-shm", "-journal"):
                Path(str(target) + suffix).unlink(missing_ok=True)
            raise
        dst.dispose()
    finally:
        src.dispose()
    return SlimCopy(display_url(url), target, rows, target.stat().st_size)


__all__ = ["LEFT_OUT", "SlimCopy", "slim_copy"]
