"""twoterm claims: the paper's findings (or a claims file's) checked against the database, one verdict per claim."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import DbOption, app_db, handles_errors, out, rich_table


@handles_errors
def claims(
    which: Annotated[str, typer.Argument(metavar="[paper|FILE.toml]", help="The built-in claims (paper) or a claims file.")] = "paper",
    db: DbOption = None,
    policy: Annotated[Optional[str], typer.Option("--policy", metavar="KIND", help="Only this policy group (scripted, bc, openvla); default: each group the database has.")] = None,
) -> None:
    """Check each claim against the stored episodes: the paper's value, this database's with its 95% interval and test, a verdict.

    Verdicts: reproduced (the interval meets the paper's value and, for an effect the paper found significant,
    excludes no effect), same direction (the interval lies wholly on the paper's side of no effect but misses its
    value), not reproduced, not run (an arm is missing). docs/report.md states the rule.
    """
    from ..results.report import load_arms
    from ..results.report.claims import claims_tables, evaluate, load_claims, policies
    from ..store import open_store
    from ..store.engine import StoreError, database_url, sqlite_path

    cs = load_claims(which)  # a bad file is refused before the database is opened
    db = app_db(db)
    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run a study first (twoterm study paper)")
    arms = load_arms(open_store(db, readonly=True))
    groups = policies(arms)
    if not groups:
        raise StoreError("no finished episodes in the database; run a study first (twoterm study paper)")
    if policy is not None and policy not in groups:
        raise InputError(f"--policy {policy}: the database has no episodes of that policy group; it has {', '.join(groups)}")
    for t in claims_tables(evaluate(cs, arms, policy), cs):
        out.print(rich_table(t))
