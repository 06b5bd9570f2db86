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
from typing import Annotated, Iterator, Optional

import typer
from rich.table import Table
from rich.text import Text

from ..errors import InputError
from ..store.readonly import DEFAULT_TIMEOUT_S, QueryCancelled, stream, unique_columns
from .common import DbOption, app_db, error_line, handles_errors, out, say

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
    if v is None:
        return "NULL"
    if isinstance(v, float):
        # Seven significant digits read at a glance; csv, tsv and json keep every digit.
        return f"{v:.7g}"
    return str(v)


def _boolean_columns() -> set[str]:
    """Return the names of the schema's boolean columns (SQLite stores them as 0/1)."""
    from sqlalchemy import Boolean

    from ..store.models import Base

    return {c.name for t in Base.metadata.tables.values() for c in t.columns if isinstance(c.type, Boolean)}


def _json_value(v, boolean: bool = False):
    if isinstance(v, float) and not math.isfinite(v):
        return None  # JSON has no NaN or infinity
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v).hex()
    if boolean and isinstance(v, int) and v in (0, 1):
        return bool(v)
    return v


@handles_errors
def sql(
    statement: Annotated[str, typer.Argument(help="One SELECT (or read-only PRAGMA) statement.")],
    db: DbOption = None,
    format: Annotated[Optional[Format], typer.Option("--format", "-f", metavar="table|csv|tsv|json", show_default="table on a terminal, csv when piped",
                                                    help=f"table (the first {TABLE_ROWS} rows, fitted to the terminal), or csv, tsv, json (every row, streamed, every digit).")] = None,
    timeout: Annotated[float, typer.Option("--timeout", metavar="SECONDS", help="Stop the query after SECONDS (0: no limit).")] = DEFAULT_TIMEOUT_S,
) -> None:
    """Run one read-only SQL statement and print its rows as they come; writing statements are refused.

    On a terminal the rows print as a table that fits its width (floats to 7
    significant digits, never cut); piped or redirected they print as CSV
    unless --format says otherwise. JSON is a list of objects, one per row;
    the schema's boolean columns (success, rejected, contact, fallback_held,
    no_direction) come back as true/false; a column name that repeats gets a
    suffix (a, a_2, a_3) so no value is lost.
    """
    if format is None:
        format = Format.table if sys.stdout.isatty() else Format.csv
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
    cells, more = [], False
    for i, r in enumerate(rows):
        if i == TABLE_ROWS:
            more = True
            break
        cells.append([_cell(v) for v in r])
    widths = [max([len(c)] + [len(r[k]) for r in cells]) for k, c in enumerate(rows.columns)]
    if sum(widths) + 3 * len(widths) + 1 > out.width:
        _records(rows.columns, cells)
    else:
        _grid(rows.columns, cells)
    if more:
        error_line(f"showing the first {TABLE_ROWS} rows; --format csv, tsv or json prints them all", "note:", "yellow")


def _records(columns: list[str], cells: list[list[str]]) -> None:
    # Too wide for the terminal: one record per block, a column per line (as psql's expanded display).
    key = max(map(len, columns), default=0)
    for i, r in enumerate(cells, 1):
        say((f"-[ row {i} ]" + "-" * max(0, min(out.width, 60) - 10 - len(str(i))), "dim"))
        for c, v in zip(columns, r):
            say(c.ljust(key), " | ", v)


def _grid(columns: list[str], cells: list[list[str]]) -> None:
    t = Table()
    for k, c in enumerate(columns):
        col = [r[k] for r in cells]
        if col and all(_is_number(x) for x in col):
            # A number is never squeezed into "-0.000…": its column keeps its widest cell.
            t.add_column(Text(c), justify="right", no_wrap=True, min_width=max([len(c)] + list(map(len, col))))
        else:
            t.add_column(Text(c), overflow="fold")
    for r in cells:
        t.add_row(*(Text(x) for x in r))
    out.print(t)


def _delimited(rows, delimiter: str) -> None:
    w = csv.writer(sys.stdout, delimiter=delimiter, lineterminator="\n")
    w.writerow(rows.columns)
    for r in rows:
        w.writerow(r)


def _is_number(text: str) -> bool:
    if text == "NULL":
        return True
    try:
        float(text)
    except ValueError:
        return False
    return True


def _json(rows) -> None:
    keys = unique_columns(rows.columns)
    flags = _boolean_columns()
    boolean = [c.rsplit(".", 1)[-1] in flags for c in rows.columns]
    write = sys.stdout.write
    write("[")
    first = True
    for r in rows:
        write("\n " if first else ",\n ")
        first = False
        write(json.dumps({k: _json_value(v, b) for k, v, b in zip(keys, r, boolean)}, default=str))
    write("\n]\n" if not first else "]\n")
