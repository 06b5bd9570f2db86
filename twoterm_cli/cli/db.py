"""twoterm db: create, upgrade and inspect the results database."""

from __future__ import annotations

import typer
from rich.table import Table

from ..store import engine as store_engine
from .common import DbOption, handles_errors, out

app = typer.Typer(help="Create, upgrade and inspect the results database.", no_args_is_help=True)

_TABLES = ("runs", "arms", "episodes", "steps", "step_clearances")


@app.command()
@handles_errors
def upgrade(db: DbOption = None) -> None:
    """Migrate the database to this twoterm's schema revision (creating it if new)."""
    engine = store_engine.open_engine(db, create=True, check=False)
    before = store_engine.current_revision(engine)
    known = store_engine.known_revisions()
    if before is not None and before not in known:
        raise store_engine.SchemaUnknown(f"database is at revision {before}, unknown to this twoterm; refusing to touch it")
    store_engine.upgrade(engine)
    after = store_engine.current_revision(engine)
    out.print(f"{store_engine.database_url(db)}: {before or 'new'} -> {after}", highlight=False)


@app.command()
@handles_errors
def info(db: DbOption = None) -> None:
    """Print the database's location, schema revision and row counts per table."""
    url = store_engine.database_url(db)
    engine = store_engine.open_engine(db, create=False, check=False)
    rev = store_engine.current_revision(engine)
    head = store_engine.head_revision()
    t = Table(title=f"{url}", show_header=True)
    t.add_column("table")
    t.add_column("rows", justify="right")
    from sqlalchemy import inspect, text

    names = set(inspect(engine).get_table_names())
    with engine.connect() as conn:
        for name in _TABLES:
            n = conn.execute(text(f"SELECT COUNT(*) FROM {name}")).scalar() if name in names else None
            t.add_row(name, "-" if n is None else str(n))
    state = "current" if rev == head else ("needs `twoterm db upgrade`" if rev in store_engine.known_revisions() else "unknown")
    out.print(f"revision: {rev or 'none'} (this twoterm: {head}; {state})", highlight=False)
    out.print(t)
