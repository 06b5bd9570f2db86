"""twoterm db: create, upgrade and inspect the results database."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from .common import DbOption, app_db, handles_errors, out, say

app = typer.Typer(help="Create, upgrade and inspect the results database.", no_args_is_help=True)

@app.command()
@handles_errors
def upgrade(
    db: DbOption = None,
    force: Annotated[bool, typer.Option("--force", help="Add twoterm's tables even to a database that holds other tables.")] = False,
) -> None:
    """Migrate the database to this twoterm's schema revision (creating it if new)."""
    # Imported here, not at the top: the CLI imports this module for --help (docs/architecture.md).
    from ..store import engine as store_engine

    db = app_db(db)
    url = store_engine.database_url(db)
    found = store_engine.probe(url)
    if found.revision is not None and found.revision not in store_engine.known_revisions() and found.twoterm:
        raise store_engine.SchemaUnknown(f"database is at revision {found.revision}, unknown to this twoterm; refusing to touch it")
    engine = store_engine.open_engine(db, create=True, check=False, force=force)
    before = store_engine.current_revision(engine)
    store_engine.upgrade(engine)
    after = store_engine.current_revision(engine)
    say(f"{store_engine.display_url(url)}: {before or 'new'} -> {after}")


@app.command()
@handles_errors
def info(db: DbOption = None) -> None:
    """Print the database's location, schema revision and row counts per table (it is opened read-only)."""
    from ..store import engine as store_engine

    d = store_engine.describe(app_db(db))
    t = Table(title=Text(d.url), show_header=True)
    t.add_column("table")
    t.add_column("rows", justify="right")
    for name, n in d.rows.items():
        t.add_row(name, "-" if n is None else str(n))
    say(f"revision: {d.revision or 'none'} (this twoterm: {d.head}; {d.state})")
    out.print(t)
    steps = d.rows.get("steps")
    if d.steps_inherited and steps:
        say(f"steps: {steps} stored, of which {d.steps_inherited} ({100 * d.steps_inherited / steps:.0f}%) were "
            "inherited from a shared trunk or branch rather than simulated again")
    _print_provenance(d.provenance)


@app.command()
@handles_errors
def slim(
    out_path: Annotated[str, typer.Argument(metavar="OUT.db", help="The new SQLite file (must not exist).")],
    db: DbOption = None,
) -> None:
    """Write a slim copy of the database (runs, arms, episodes, activations; no per-step rows) to publish beside a report.

    `twoterm compare` checks a run against the slim copy episode by episode; the
    step-level tables are compared only where both databases store them.
    """
    from ..store.slim import LEFT_OUT, slim_copy

    done = slim_copy(app_db(db), out_path)
    counts = ", ".join(f"{n} {t}" for t, n in done.rows.items())
    say(f"{done.target}: {counts} ({done.bytes / 1e6:.1f} MB); {' and '.join(LEFT_OUT)} left out")


def _print_provenance(groups) -> None:
    # One block per build (what can change a number); the runs' executor and workers beside their ids.
    if not groups:
        return
    if len(groups) > 1:
        say(f"provenance: the runs come from {len(groups)} different builds or machines; "
            "results from different ones may differ in the last digits or in a few outcomes (docs/guarantees.md)")
    for prov, runs in groups:
        say(f"runs {_ranges(runs)}: {prov.summary()}")
        if prov.recorded:
            say(f"  commit {prov.git_commit}; CPU flags: {prov.cpu_flags}; numpy SIMD: {prov.numpy_simd}; "
                f"LIBERO: {prov.libero}; executor {prov.executor}, {prov.workers if prov.workers is not None else 'unknown'} workers")


def _ranges(ids: list[int]) -> str:
    """Return sorted ids as '1-3, 5'."""
    out, start, prev = [], None, None
    for i in sorted(ids):
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = i
    if start is not None:
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(out)
