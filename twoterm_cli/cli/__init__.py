"""The twoterm command line: thin Typer commands over the library."""

from __future__ import annotations

import typer

from . import db as _db
from . import experiments as _ex
from . import report as _report
from . import sql as _sql
from . import workcells as _workcells

app = typer.Typer(
    name="twoterm",
    help="Runtime safety filters around two-terminal hazards: run simulated experiments, store every step, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
for _name in ("reach", "occupancy", "frontier", "fallback", "noise"):
    app.command(_name)(getattr(_ex, _name))
app.command("report")(_report.report)
app.add_typer(_workcells.app, name="workcells")
app.add_typer(_db.app, name="db")
app.command("sql")(_sql.sql)


@app.callback()
def _root() -> None:
    """twoterm: experiments on predicate, margin and fallback of a runtime filter.

    Lengths are millimetres on the command line and in reports, metres in the
    database (columns named *_m). Every command takes --db PATH|URL (or
    $TWOTERM_DB; default ./twoterm.db).
    """


def main() -> None:
    """Run the twoterm command line."""
    app()
