"""twoterm power: the matched episodes McNemar's exact test needs to detect a difference (at a given discordance or a pilot's)."""

from __future__ import annotations

import math
from typing import Annotated, Optional

import typer

from ..errors import InputError
from ..results.stats import EXACT_SCAN_MAX, SAMPLE_SIZE_CAP, mcnemar_power, sample_size
from .common import DbOption, app_db, handles_errors, say


def _rate(value: float, option: str, low_open: bool = False) -> float:
    if not math.isfinite(value) or value < 0 or value > 1 or (low_open and value == 0):
        raise InputError(f"{option} must be a probability in {'(0' if low_open else '[0'}, 1], got {value:g}")
    return value


def _pilot(db: str | None, arms: str, outcome: str, allowance: float):
    """Return the pilot of ``--arms A,B`` read from the database (imported here: the plain planner needs no database)."""
    if not math.isfinite(allowance) or allowance < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    from ..results.report.pilot import read_pilot, split_arms
    from ..store import open_store

    store = open_store(app_db(db), readonly=True)
    return read_pilot(store, *split_arms(store, arms), outcome, allowance / 1000.0)


@handles_errors
def power(
    p_discordant: Annotated[Optional[float], typer.Option("--p-discordant", metavar="X", show_default=False,
                                                          help="Share of matched episodes whose outcomes differ between the arms (0-1); or read it from a pilot with --arms.")] = None,
    difference: Annotated[float, typer.Option("--difference", metavar="D", show_default=False,
                                              help="The difference of the two rates to detect (0-1, at most X).")] = ...,
    alpha: Annotated[float, typer.Option("--alpha", metavar="A", help="Two-sided significance level.")] = 0.05,
    target: Annotated[float, typer.Option("--power", metavar="P", help="Power to reach.")] = 0.8,
    arms: Annotated[Optional[str], typer.Option("--arms", metavar="A,B", show_default=False,
                                                help="Plan from a pilot: two stored arms (ids, or labels as the report prints them); X is their observed discordance on the seeds both ran ok.")] = None,
    db: DbOption = None,
    outcome: Annotated[str, typer.Option("--outcome", metavar="hazard|success", help="The pilot's outcome: hazard (at --allowance) or success.")] = "hazard",
    allowance: Annotated[float, typer.Option("--allowance", metavar="MM", help="The pilot's hazard allowance, mm.")] = 20.0,
) -> None:
    """Print how many matched episodes McNemar's exact test needs to detect a difference D.

    Exact binomial power: of n matched episodes, Binomial(n, X) differ, and
    of those each goes the second arm's way with probability (X + D) / 2X.
    The normal approximation brackets n first; where it is at most 5000 the
    exact test's first n is given, above that the approximation (said so),
    and above 10^12 "more than" that. Any input answers at once. With --arms
    A,B (and --db) X is read from a pilot: the share of the seeds both arms
    ran ok on which their outcome differs, (b + c) / n, printed first.
    """
    if (p_discordant is None) == (arms is None):
        raise InputError("give --p-discordant X, or --arms A,B to read it from a pilot in --db (not both)")
    _rate(difference, "--difference", low_open=True)
    if not 0 < alpha < 1:
        raise InputError(f"--alpha must lie in (0, 1), got {alpha:g}")
    if not 0 < target < 1:
        raise InputError(f"--power must lie in (0, 1), got {target:g}")
    if arms is not None:
        pilot = _pilot(db, arms, outcome, allowance)
        p_discordant, source = pilot.discordance, f"the pilot's discordance {pilot.discordance:.3g}"
        say(pilot.describe())
    else:
        _rate(p_discordant, "--p-discordant", low_open=True)
        source = f"--p-discordant {p_discordant:g}"
    try:
        size = sample_size(p_discordant, difference, target, alpha)
    except ValueError as exc:
        raise InputError(f"--difference {difference:g} with {source}: {exc}") from None
    given = f"discordance {p_discordant:.3g}, difference {difference:g}"
    if size.exact:
        got = mcnemar_power(size.n, p_discordant, difference, alpha)
        say(f"{size.n} matched episodes (power {got:.3f} at alpha {alpha:g}, two-sided McNemar exact test; {given})")
    elif size.n is not None:
        say(f"about {size.n:,} matched episodes (normal approximation to McNemar's test at power {target:g}, alpha {alpha:g}; "
            f"above {EXACT_SCAN_MAX:,} the exact test's first n is not searched; {given})")
    else:
        approx = "overflows a float" if size.approximate == float("inf") else f"is {size.approximate:.3g}"
        say(f"more than {SAMPLE_SIZE_CAP:.0e} matched episodes (the normal approximation {approx}; "
            f"a difference this small cannot be measured by matched episodes; {given})".replace("1e+12", "10^12"))
