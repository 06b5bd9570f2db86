"""Options and error handling shared by the commands."""

from __future__ import annotations

import functools
import sys
from typing import Annotated, Callable, Optional

import typer
from rich.console import Console

from ..store import StoreError

err = Console(stderr=True)
# Tables go to stdout; when it is a pipe or file, do not squeeze them into 80 columns.
out = Console(width=None if sys.stdout.isatty() else 200)

DbOption = Annotated[
    Optional[str],
    typer.Option("--db", envvar="TWOTERM_DB", help="Results database: a file path or SQLAlchemy URL [default: ./twoterm.db]."),
]


def handles_errors(fn: Callable) -> Callable:
    """Turn the library's own errors into a one-line message and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (StoreError, ValueError, FileNotFoundError) as exc:
            err.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper
