"""twoterm report: the paper's tables and frontier figures from the database."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import DbOption, app_db, err, handles_errors, out, rich_table, say


@handles_errors
def report(
    db: DbOption = None,
    out_dir: Annotated[Optional[Path], typer.Option("--out", metavar="DIR", help="Write DIR/index.html (one self-contained page), each table as .md, .csv and .tex, and the figures, into DIR.")] = None,
    allowance: Annotated[Optional[float], typer.Option("--allowance", metavar="MM", show_default="20; 10 for the carried objects, as in the paper", help="Hazard allowance, mm; re-scored from the stored clearances.")] = None,
    workcell: Annotated[Optional[str], typer.Option("--workcell", "-w", metavar="NAME", help="Only arms on this workcell.")] = None,
    policy: Annotated[Optional[str], typer.Option("--policy", metavar="NAME", help="Only arms of this policy.")] = None,
    run: Annotated[Optional[int], typer.Option("--run", metavar="N", help="Only arms that run N recorded episodes for, and the unfiltered arms they are compared with.")] = None,
    error_bars: Annotated[bool, typer.Option("--error-bars/--no-error-bars", metavar="", help="Wilson 95% error bars on the frontier figure.")] = True,
    arms_opt: Annotated[Optional[str], typer.Option("--arms", metavar="LIST", help="Figures show only these arms (and the unfiltered ones): arm ids or predicate/fallback names, comma-separated.")] = None,
    exclude: Annotated[Optional[str], typer.Option("--exclude", metavar="LIST", help="Figures leave out these arms: arm ids or predicate/fallback names (none: the unfiltered arm).")] = None,
    traces: Annotated[int, typer.Option("--traces", metavar="N", help="With --out: per arm, embed at most N clearance traces of its hazardous or discordant episodes in index.html's episode tables (0: the tables without traces).")] = 20,
    scenes: Annotated[Optional[str], typer.Option("--scenes", metavar="SOURCE", help="With --out: read the report's claims table on this scene source's workcells (libero: a paper-libero database; twoterm claims --scenes); default: the arms' own where all are on one source, else home-built.")] = None,
) -> None:
    """Print the paper's tables from the database; --out DIR also writes DIR/index.html, Markdown, CSV, LaTeX and figures."""
    # Imported here, not at the top: the CLI imports this module for --help (docs/architecture.md).
    from ..results.report import build_report, load_arms
    from ..results.report.claims import HOME, arms_scene, claims_report, load_claims
    from ..results.report.drill import episode_drill
    from ..results.report.files import ArmSelection, prepare_dir, write_report
    from ..results.report.provenance import report_provenance
    from ..store import open_store
    from ..store.engine import StoreError, database_url, sqlite_path

    db = app_db(db)
    selection = ArmSelection.parse(arms_opt, exclude)
    claims_set = load_claims("paper")
    claims_set.scene(scenes)  # a scene the claims do not map to is refused first, naming it
    if allowance is not None and (not math.isfinite(allowance) or allowance < 0):
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    if traces < 0:
        raise InputError(f"--traces must be >= 0, got {traces}")
    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run an experiment first (e.g. twoterm frontier)")
    store = open_store(db, readonly=True)
    arms = load_arms(store, workcell=workcell, policy=policy, run=run)
    if not any(a.n for a in arms):
        raise StoreError("no finished episodes match; check --workcell, --policy and --run (twoterm sql \"SELECT * FROM arm_summary\")")
    if out_dir is not None and scenes is None and (scenes := arms_scene(arms, claims_set)) is not None:  # claims: --out only
        say(f"note: the claims table reads the {scenes} workcells, the only scene source these arms are on "
            f"(--scenes {HOME} for the home-built ones)", console=err)
    a_m = (20.0 if allowance is None else allowance) / 1000.0
    tables = build_report(arms, a_m, None if allowance is None else a_m)
    if out_dir is not None:
        prepare_dir(out_dir)  # before printing anything: a wrong --out is the user's to fix first
    for t in tables:
        out.print(rich_table(t))
    prov = report_provenance(store, [a.id for a in arms])
    if prov.warning():
        say(f"note: {prov.warning()}", console=err)
    if out_dir is not None:
        written = write_report(out_dir, tables, arms, a_m, error_bars, selection, source=f"twoterm report --db {db or 'twoterm.db'}"
                               + (f" --run {run}" if run is not None else ""), claims=claims_report(arms, claims_set, scenes), provenance=prov,
                               episodes=episode_drill(store, arms, a_m, None if allowance is None else a_m, traces))
        figures = [p.name for p in written if p.suffix == ".png"]
        say(f"wrote {len(tables)} tables and {len(figures)} figures to {out_dir}; open {out_dir / 'index.html'}")
