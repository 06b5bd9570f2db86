"""twoterm claims: the paper's findings (or a claims file's) checked against the database, one verdict per claim."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import DbOption, app_db, err, handles_errors, out, rich_table, say


@handles_errors
def claims(
    which: Annotated[str, typer.Argument(metavar="[paper|PROTOCOL|FILE.toml]", help="The built-in claims (paper), a built-in protocol's (paper-libero: the paper's claims on the LIBERO workcells) or a claims file.")] = "paper",
    db: DbOption = None,
    policy: Annotated[Optional[str], typer.Option("--policy", metavar="KIND", help="Only this policy group (scripted, bc, openvla); default: each group the database has.")] = None,
    scenes: Annotated[Optional[str], typer.Option("--scenes", metavar="SOURCE", help="Read the claims on this scene source's workcells (libero: each workcell a claim names replaced by its LIBERO counterpart, from the claims file's [scenes.libero]; home-built: the workcells the claims name); default: the protocol's, else the arms' own where all are on one source, else home-built.")] = None,
) -> None:
    """Check each claim against the stored episodes: the paper's value, this database's with its 95% interval and test, a verdict.

    Verdicts: reproduced (the interval meets the paper's value and, for an
    effect the paper found significant, excludes no effect), same direction
    (the interval lies wholly on the paper's side of no effect but misses
    its value), not reproduced, not run (an arm is missing, or a workcell
    has no counterpart in --scenes). docs/report.md states the rule.
    """
    from ..results.report import load_arms
    from ..results.report.claims import HOME, arms_scene, builtin_claims, claims_tables, evaluate, load_claims, policies, protocol_claims
    from ..running.experiments.study import builtin_protocols, load_protocol
    from ..store import open_store
    from ..store.engine import StoreError, database_url, sqlite_path

    if which not in builtin_claims() and which in builtin_protocols():  # a protocol's claims, in its scenes
        proto = load_protocol(which)
        cs, scenes = protocol_claims(proto.claims, proto.claims_scenes, proto.source), scenes or proto.claims_scenes
    else:
        cs = load_claims(which)  # a bad file or scene is refused before the database is opened
    cs.scene(scenes)  # a scene the claims do not map to is refused first, naming it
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
    if scenes is None and (scenes := arms_scene(arms, cs)) is not None:
        say(f"note: the claims are read on the {scenes} workcells, the only scene source the database's arms are on "
            f"(--scenes {HOME} for the home-built ones)", console=err)
    for t in claims_tables(evaluate(cs, arms, policy, scenes), cs, scenes):
        out.print(rich_table(t))
