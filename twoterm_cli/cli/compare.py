"""twoterm compare: do two results databases agree, arm by arm?"""

from __future__ import annotations

import math
from enum import Enum
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import err, handles_errors, say


class Format(str, Enum):
    md = "md"
    csv = "csv"
    json = "json"


@handles_errors
def compare(
    db_a: Annotated[str, typer.Argument(metavar="DB_A", help="First database: a file path or SQLAlchemy URL (opened read-only).")],
    db_b: Annotated[str, typer.Argument(metavar="DB_B", help="Second database: a file path or SQLAlchemy URL (opened read-only).")],
    allowance: Annotated[float, typer.Option("--allowance", metavar="MM", help="Hazard allowance, mm: an episode is a hazard when its tightest simultaneous clearance is <= this.")] = 20.0,
    workcell: Annotated[Optional[str], typer.Option("--workcell", "-w", metavar="NAME", help="Only arms on this workcell.")] = None,
    arm: Annotated[Optional[list[str]], typer.Option("--arm", metavar="ARM", help="Only these arms (repeatable): an arm id of DB_A, a config-hash prefix (6+ hex digits), or a predicate or fallback name (none: the unfiltered arm).")] = None,
    fmt: Annotated[Format, typer.Option("--format", help="md: a table with the lone arms, the test and both databases' provenance; csv: one row per matched arm; json: everything.")] = Format.md,
) -> None:
    """Compare two databases arm by arm: identical episodes, discordant outcomes, McNemar's exact p, a verdict.

    Arms match by their stored identity (arms.config_hash: everything that
    changes an episode; provenance is not part of it). On the seeds both
    hold, an episode is identical when its episode, step, clearance and
    occupancy rows are equal in every column but row ids, run ids, wall time
    and inherited steps. Outcomes (success; hazard at --allowance) are
    compared on the seeds stored ok in both with the exact McNemar test per
    arm, Holm-Bonferroni-adjusted over all 2 x (matched arms) tests at a
    family-wise alpha of 0.05. Verdict per arm: identical; numerically
    different, same outcomes (no discordant pair); outcomes differ within
    chance (no adjusted p < 0.05); outcomes differ. Arms in one database only
    are listed. Exit code 0 when every matched arm is identical, 1 when some
    differ, 2 on an error (a missing or non-twoterm database, different
    schema revisions, no arm in both).
    """
    if not math.isfinite(allowance) or allowance < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    from ..results.report.agreement import check_arm_tokens, compare_databases, summary, to_csv, to_json, to_markdown

    render = {Format.md: to_markdown, Format.csv: to_csv, Format.json: to_json}[fmt]
    ag = compare_databases(db_a, db_b, allowance / 1000.0, workcell, check_arm_tokens(arm or ()))
    typer.echo(render(ag), nl=False)
    if fmt is not Format.md:
        say(summary(ag), console=err)
    raise typer.Exit(0 if ag.identical else 1)
