"""Options and error handling shared by the commands."""

from __future__ import annotations

import functools
from typing import Annotated, Callable, Optional

import typer
from rich.console import Console

from ..store import StoreError

err = Console(stderr=True)
out = Console()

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
