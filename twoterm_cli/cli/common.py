"""Options, printing and error handling shared by the commands.

Rich parses ``[...]`` in strings as markup. Only the program's own text is
printed as markup; anything that comes from the user or the data (names,
paths, messages, table cells) goes through :func:`plain`, :func:`say` or
:func:`rich_table`, which print it literally (``markup=False`` alone would
still turn ``:smile:`` into an emoji).
"""

from __future__ import annotations

import functools
import sys
from typing import Annotated, Callable, Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..errors import TwotermError
from ..report.tables import TableData

err = Console(stderr=True)
# Tables go to stdout; when it is a pipe or file, do not squeeze them into 80 columns.
out = Console(width=None if sys.stdout.isatty() else 200)

#: What a command reports as a one-line error with exit code 2. The last three
#: are listed until their classes derive from TwotermError's subclasses.
EXPECTED_ERRORS = (TwotermError,)

DbOption = Annotated[
    Optional[str],
    typer.Option("--db", envvar="TWOTERM_DB", help="Results database: a file path or SQLAlchemy URL [default: ./twoterm.db]."),
]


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


def handles_errors(fn: Callable) -> Callable:
    """Turn the library's own errors into a one-line message and exit code 2 (anything else is a bug: traceback)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except EXPECTED_ERRORS as exc:
            error_line(str(exc))
            raise typer.Exit(2) from None

    return wrapper
