"""twoterm report: the paper's tables and frontier figures from the database."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError, TwotermError
from ..report import build_report, load_arms
from ..report.figure import write_frontier
from ..report.render import to_csv, to_latex, to_markdown
from ..store import open_store
from ..store.engine import StoreError, database_url, sqlite_path
from .common import DbOption, handles_errors, out, rich_table, say


class ReportNotWritten(TwotermError):
    """The report files could not be written where --out points (a file, a read-only place, a full disk)."""


@handles_errors
def report(
    db: DbOption = None,
    out_dir: Annotated[Optional[Path], typer.Option("--out", help="Write each table as .md, .csv and .tex, and the figures, into DIR.")] = None,
    allowance: Annotated[Optional[float], typer.Option("--allowance", help="Hazard allowance in mm; re-scored from stored clearances [default: 20, and 10 for the carried-objects table as in the paper].")] = None,
    workcell: Annotated[Optional[str], typer.Option("--workcell", "-w", help="Only arms on this workcell.")] = None,
    policy: Annotated[Optional[str], typer.Option("--policy", help="Only arms of this policy.")] = None,
    run: Annotated[Optional[int], typer.Option("--run", help="Only arms that run N recorded episodes for.")] = None,
    error_bars: Annotated[bool, typer.Option("--error-bars", help="Wilson 95% error bars on the frontier figure.")] = False,
) -> None:
    """Print the paper's tables from the database; --out DIR also writes Markdown, CSV, LaTeX and figures."""
    if allowance is not None and (not math.isfinite(allowance) or allowance < 0):
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run an experiment first (e.g. twoterm frontier)")
    store = open_store(db, readonly=True)
    arms = load_arms(store, workcell=workcell, policy=policy, run=run)
    if not any(a.n for a in arms):
        raise StoreError("no finished episodes match; check --workcell, --policy and --run (twoterm sql \"SELECT * FROM arm_summary\")")
    a_m = (20.0 if allowance is None else allowance) / 1000.0
    tables = build_report(arms, a_m, None if allowance is None else a_m)
    if out_dir is not None:
        # Before printing anything: a wrong --out is the user's to fix first.
        _prepare(out_dir)
    for t in tables:
        out.print(rich_table(t))
    if out_dir is not None:
        groups: dict[str, list] = {}
        for a in arms:
            if a.n:
                groups.setdefault(f"{a.config.workcell} ({a.config.policy})", []).append(a)
        groups = {k: v for k, v in groups.items() if any(x.config.filtered and x.config.noise_kind == "none" for x in v)}
        try:
            for t in tables:
                (out_dir / f"{t.key}.md").write_text(to_markdown(t))
                (out_dir / f"{t.key}.csv").write_text(to_csv(t))
                (out_dir / f"{t.key}.tex").write_text(to_latex(t))
            if groups:
                write_frontier(groups, a_m, out_dir, error_bars)
        except OSError as exc:
            where = exc.filename or out_dir
            raise ReportNotWritten(f"--out {out_dir}: cannot write {where}: {exc.strerror or exc}") from None
        say(f"wrote {len(tables)} tables{' and frontier.png/pdf' if groups else ''} to {out_dir}")


def _prepare(out_dir: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ReportNotWritten(f"--out {out_dir} is not a directory (it, or a folder above it, is a file)") from None
    except OSError as exc:
        raise ReportNotWritten(f"--out {out_dir}: cannot create it: {exc.strerror or exc}") from None
