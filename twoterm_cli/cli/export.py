"""twoterm export: one tidy row per arm and episode, as CSV or Parquet, for pandas, DuckDB or R."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import DbOption, app_db, app_quiet, err, handles_errors, say


def _arm_ids(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--arms must be arm ids, comma-separated, got {text!r}") from None


@handles_errors
def export(
    db: DbOption = None,
    allowance: Annotated[float, typer.Option("--allowance", metavar="MM", help="Hazard allowance, mm: the hazard flag, hazard_steps and cost_return are scored at it from the stored clearances.")] = 20.0,
    fmt: Annotated[Optional[str], typer.Option("--format", metavar="csv|parquet", show_default="by --out's suffix, else csv", help="csv or parquet (Parquet needs the 'parquet' extra: pyarrow).")] = None,
    out_file: Annotated[Optional[Path], typer.Option("--out", metavar="FILE", show_default="CSV to stdout", help="File to write (written whole or not at all).")] = None,
    workcell: Annotated[Optional[str], typer.Option("--workcell", "-w", metavar="NAME", help="Only arms on this workcell.")] = None,
    policy: Annotated[Optional[str], typer.Option("--policy", metavar="NAME", help="Only arms of this policy.")] = None,
    arms: Annotated[Optional[str], typer.Option("--arms", metavar="IDS", help="Only these arm ids, comma-separated.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", metavar="", help="No summary on stderr.")] = False,
) -> None:
    """Write every stored episode as one row: the arm's labels and parameters, outcome, hazard and cost at the allowance.

    Columns (docs/report.md, "Per-episode export"): arm_label and
    policy_label as the report prints them, every arm parameter (predicate,
    margin_mm, floor_mm, fallback and fallback_*, noise, policy, workcell,
    backend, ...), then seed, status, success, interventions,
    tightest_clearance_mm, hazard, hazard_steps, first_hazard_step and
    cost_return (the sum over steps of
    1[min over pairs of max_j d_j <= allowance]).
    """
    if not math.isfinite(allowance) or allowance < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    if fmt is None:
        fmt = "parquet" if out_file is not None and out_file.suffix.lower() in (".parquet", ".pq") else "csv"
    fmt = fmt.lower()
    db = app_db(db)
    from ..results.report.export import write_export
    from ..store import open_store
    from ..store.engine import StoreError, database_url, sqlite_path

    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run an experiment first (e.g. twoterm frontier)")
    if fmt == "parquet" and out_file is None:
        raise InputError("Parquet output needs a file: give --out FILE.parquet")
    store = open_store(db, readonly=True)
    try:
        res = write_export(store, allowance / 1000.0, out_file if out_file is not None else sys.stdout, fmt,
                           workcell=workcell, policy=policy, arm_ids=_arm_ids(arms))
    except BrokenPipeError:
        # The reader (head, less) went away: stop quietly, as cat does (and as twoterm sql).
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise typer.Exit(0) from None
    if not app_quiet(quiet):
        where = str(res.path) if res.path else "stdout"
        say(f"wrote {res.rows} episodes of {res.arms} arms ({len(res.columns)} columns, {res.format}) to {where}",
            console=err)
