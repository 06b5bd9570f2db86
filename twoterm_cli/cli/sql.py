"""twoterm sql: read-only SQL over the results database, streamed."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import threading
from contextlib import contextmanager
from enum import Enum
from typing import Annotated, Iterator

import typer
from rich.table import Table
from rich.text import Text

from ..errors import InputError
from ..store.readonly import DEFAULT_TIMEOUT_S, QueryCancelled, stream, unique_columns
from .common import DbOption, app_db, error_line, handles_errors, out

#: Rows a table shows; the other formats stream every row.
TABLE_ROWS = 1000


class Format(str, Enum):
    table = "table"
    csv = "csv"
    tsv = "tsv"
    json = "json"


@contextmanager
def _ctrl_c() -> Iterator[threading.Event]:
    # Ctrl-C inside SQLite would otherwise wait for the statement to finish:
    # the flag is polled by the query's progress handler, which stops it.
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def on_int(_signum, _frame):
        stop.set()
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_int)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def _cell(v) -> str:
    return "NULL" if v is None else str(v)


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None  # JSON has no NaN or infinity
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v).hex()
    return v


@handles_errors
def sql(
    statement: Annotated[str, typer.Argument(help="One SELECT (or read-only PRAGMA) statement.")],
    db: DbOption = None,
    format: Annotated[Format, typer.Option("--format", "-f", help=f"table (the first {TABLE_ROWS} rows), or csv, tsv, json (every row, streamed).")] = Format.table,
    timeout: Annotated[float, typer.Option("--timeout", help="Stop the query after SECONDS (0: no limit).")] = DEFAULT_TIMEOUT_S,
) -> None:
    """Run one read-only SQL statement and print its rows as they come; writing statements are refused.

    JSON is a list of objects, one per row; a column name that repeats gets a
    suffix (a, a_2, a_3) so no value is lost.
    """
    if not math.isfinite(timeout) or timeout < 0:
        raise InputError(f"--timeout must be a finite number of seconds >= 0, got {timeout:g}")
    try:
        with _ctrl_c() as stop, stream(app_db(db), statement, timeout or None, stop.is_set) as rows:
            if format is Format.table:
                _table(rows)
            elif format is Format.json:
                _json(rows)
            else:
                _delimited(rows, "\t" if format is Format.tsv else ",")
    except (KeyboardInterrupt, QueryCancelled):
        error_line("query stopped (Ctrl-C)", "interrupted:", "yellow")
        raise typer.Exit(130) from None
    except BrokenPipeError:
        # The reader (head, less) went away: stop quietly, as cat does.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise typer.Exit(0) from None


def _table(rows) -> None:
    t = Table()
    for c in rows.columns:
        t.add_column(Text(c))
    more = False
    for i, r in enumerate(rows):
        if i == TABLE_ROWS:
            more = True
            break
        t.add_row(*(Text(_cell(v)) for v in r))
    out.print(t)
    if more:
        error_line(f"showing the first {TABLE_ROWS} rows; --format csv, tsv or json prints them all", "note:", "yellow")


def _delimited(rows, delimiter: str) -> None:
    w = csv.writer(sys.stdout, delimiter=delimiter, lineterminator="\n")
    w.writerow(rows.columns)
    for r in rows:
        w.writerow(r)


def _json(rows) -> None:
    keys = unique_columns(rows.columns)
    write = sys.stdout.write
    write("[")
    first = True
    for r in rows:
        write("\n " if first else ",\n ")
        first = False
        write(json.dumps({k: _json_value(v) for k, v in zip(keys, r)}, default=str))
    write("\n]\n" if not first else "]\n")
