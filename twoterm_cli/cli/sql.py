"""twoterm sql: read-only SQL over the results database."""

from __future__ import annotations

import csv
import json
import sys
from enum import Enum
from typing import Annotated

import typer
from rich.table import Table

from ..store.readonly import query
from .common import DbOption, handles_errors, out


class Format(str, Enum):
    table = "table"
    csv = "csv"
    json = "json"


@handles_errors
def sql(
    statement: Annotated[str, typer.Argument(help="One SELECT (or read-only PRAGMA) statement.")],
    db: DbOption = None,
    format: Annotated[Format, typer.Option("--format", "-f", help="Output format.")] = Format.table,
) -> None:
    """Run one read-only SQL statement and print the result; writing statements are refused."""
    cols, rows = query(db, statement)
    if format is Format.csv:
        w = csv.writer(sys.stdout)
        w.writerow(cols)
        w.writerows(rows)
    elif format is Format.json:
        json.dump([dict(zip(cols, r)) for r in rows], sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
    else:
        t = Table(*cols)
        for r in rows:
            t.add_row(*("NULL" if v is None else str(v) for v in r))
        out.print(t)
