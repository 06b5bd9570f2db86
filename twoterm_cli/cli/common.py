"""Options, printing and error handling shared by the commands.

Rich parses ``[...]`` in strings as markup. Only the program's own text is
printed as markup; anything that comes from the user or the data (names,
paths, messages, table cells) goes through :func:`plain`, :func:`say` or
:func:`rich_table`, which print it literally (``markup=False`` alone would
still turn ``:smile:`` into an emoji).
"""

from __future__ import annotations

import contextvars
import functools
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Callable, Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..errors import TwotermError

if TYPE_CHECKING:  # the report package loads scipy and statsmodels; every command imports this module
    from ..results.report.tables import TableData

err = Console(stderr=True)
# Tables go to stdout; when it is a pipe or file, do not squeeze them into 80 columns.
out = Console(width=None if sys.stdout.isatty() else 200)

#: What a command reports as a one-line error with exit code 2.
EXPECTED_ERRORS = (TwotermError,)

DbOption = Annotated[
    Optional[str],
    typer.Option("--db", envvar="TWOTERM_DB", metavar="PATH|URL", show_default="./twoterm.db",
                 help="Results database: a file path or SQLAlchemy URL."),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", metavar="", help="No progress display or notes on stderr.")]


@dataclass
class AppOptions:
    """The app-wide options (``twoterm --db X --quiet COMMAND``), kept in the root context's ``obj``."""

    db: str | None = None
    quiet: bool = False


#: Set by the root callback for each invocation (the root context's obj holds the same object).
APP = contextvars.ContextVar("twoterm_app_options", default=AppOptions())


def app_options() -> AppOptions:
    """Return the app-wide options of the running command (defaults outside the CLI)."""
    return APP.get()


def app_db(db: str | None) -> str | None:
    """Return the command's own --db if given, else the app-wide one (else None: $TWOTERM_DB or ./twoterm.db)."""
    return db if db is not None else app_options().db


def app_quiet(quiet: bool) -> bool:
    """Return whether the command runs quietly (its own --quiet or the app-wide one)."""
    return quiet or app_options().quiet


def plain(*parts: str | tuple[str, str]) -> Text:
    """Return a Text of literal strings; a (text, style) pair adds the program's own styling."""
    return Text.assemble(*parts)


def say(*parts: str | tuple[str, str], console: Console = out) -> None:
    """Print one line of literal text (no markup, no :emoji: codes, no highlighting)."""
    console.print(plain(*parts), highlight=False, soft_wrap=True)


def rich_table(t: TableData) -> Table:
    """Return a Rich table of ``t`` whose cells, title and notes print literally (never as markup)."""
    rt = Table(title=Text(t.title), caption=Text("; ".join(t.notes)), caption_justify="left")
    for c in t.columns:
        rt.add_column(Text(c))
    for r in t.rows:
        rt.add_row(*(Text(c) for c in r))
    return rt


def error_line(message: str, label: str = "error:", style: str = "bold red") -> None:
    """Print ``label message`` on stderr as one line, the message literally."""
    one = " ".join(str(message).split("\n"))
    err.print(plain((label, style), " ", one), highlight=False, soft_wrap=True)


def problem_lines(message: str) -> list[str]:
    """Return the lines the CLI prints for ``message``: one per problem of a list, else the message as one line.

    The library reports every problem of a file at once as ``SOURCE: N
    problems:`` and one ``  - PROBLEM`` line each (workcell and protocol
    files); each becomes ``SOURCE: PROBLEM``, a line that stands alone (for
    grep, or an editor's error list).
    """
    first, _, rest = str(message).partition("\n")
    head, sep, count = first.rpartition(": ")
    items = rest.split("\n") if rest else []
    if sep and count.endswith(" problems:") and items and all(x.startswith("  - ") for x in items):
        return [f"{head}: {x[4:]}" for x in items]
    return [" ".join(str(message).split("\n"))]


def handles_errors(fn: Callable) -> Callable:
    """Turn the library's own errors into one-line messages (one per problem) and exit code 2 (anything else is a bug: traceback)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except EXPECTED_ERRORS as exc:
            for line in problem_lines(str(exc)):
                error_line(line)
            raise typer.Exit(2) from None

    return wrapper
