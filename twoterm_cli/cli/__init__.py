"""The twoterm command line: thin Typer commands over the library."""

from __future__ import annotations

from typing import Annotated

import typer

from .. import __version__
from . import claims as _claims
from . import compare as _compare
from . import db as _db
from . import episode as _episode
from . import export as _export
from . import experiments as _ex
from . import policy as _policy
from . import power as _power
from . import render as _render
from . import report as _report
from . import sql as _sql
from . import study as _study
from . import workcells as _workcells
from .common import APP, AppOptions, DbOption, QuietOption
from .helptext import TwotermGroup

app = typer.Typer(
    name="twoterm",
    help="Runtime safety filters around two-terminal hazards: run simulated experiments, store every step, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=TwotermGroup,
)
for _name in ("reach", "occupancy", "frontier", "fallback", "noise"):
    app.command(_name)(getattr(_ex, _name))
app.command("study")(_study.study)
app.command("report")(_report.report)
app.command("claims")(_claims.claims)
app.command("power")(_power.power)
app.add_typer(_workcells.app, name="workcells")
app.add_typer(_db.app, name="db")
app.add_typer(_policy.app, name="policy")
app.command("sql")(_sql.sql)
app.command("render")(_render.render)
app.command("episode")(_episode.episode)
app.command("export")(_export.export)
app.command("compare")(_compare.compare)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"twoterm {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    db: DbOption = None,
    quiet: QuietOption = False,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, metavar="", help="Print the version and exit.")] = False,
    debug: Annotated[bool, typer.Option("--debug", metavar="",
                                        help="On an unexpected error (a bug in twoterm), print its traceback too (as TWOTERM_DEBUG=1 does).")] = False,
) -> None:
    """twoterm: experiments on predicate, margin and fallback of a runtime filter.

    Lengths are millimetres on the command line and in reports, metres in the
    database (columns named *_m). --db and --quiet work before the command
    (twoterm --db X frontier) or after it (twoterm frontier --db X).
    """
    ctx.obj = AppOptions(db=db, quiet=quiet)
    APP.set(ctx.obj)
    from .helptext import DEBUG

    DEBUG["on"] = debug


def main() -> None:
    """Run the twoterm command line: every ending is an exit status and at most one line on stderr (cli/helptext.py)."""
    from .helptext import run

    run(app)
