"""twoterm power: the matched episodes McNemar's exact test needs to detect a difference."""

from __future__ import annotations

import math
from typing import Annotated

import typer

from ..errors import InputError
from ..stats import EXACT_SCAN_MAX, SAMPLE_SIZE_CAP, mcnemar_power, sample_size
from .common import handles_errors, say


def _rate(value: float, option: str, low_open: bool = False) -> float:
    if not math.isfinite(value) or value < 0 or value > 1 or (low_open and value == 0):
        raise InputError(f"{option} must be a probability in {'(0' if low_open else '[0'}, 1], got {value:g}")
    return value


@handles_errors
def power(
    p_discordant: Annotated[float, typer.Option("--p-discordant", metavar="X", show_default=False,
                                                help="Share of matched episodes whose outcomes differ between the arms (0-1).")],
    difference: Annotated[float, typer.Option("--difference", metavar="D", show_default=False,
                                              help="The difference of the two rates to detect (0-1, at most X).")],
    alpha: Annotated[float, typer.Option("--alpha", metavar="A", help="Two-sided significance level.")] = 0.05,
    target: Annotated[float, typer.Option("--power", metavar="P", help="Power to reach.")] = 0.8,
) -> None:
    """Print how many matched episodes McNemar's exact test needs to detect a difference D.

    Exact binomial power: of n matched episodes, Binomial(n, X) differ, and
    of those each goes the second arm's way with probability (X + D) / 2X.
    The normal approximation brackets n first; where it is at most 5000 the
    exact test's first n is given, above that the approximation (said so),
    and above 10^12 "more than" that. Any input answers at once.
    """
    _rate(p_discordant, "--p-discordant", low_open=True)
    _rate(difference, "--difference", low_open=True)
    if not 0 < alpha < 1:
        raise InputError(f"--alpha must lie in (0, 1), got {alpha:g}")
    if not 0 < target < 1:
        raise InputError(f"--power must lie in (0, 1), got {target:g}")
    try:
        size = sample_size(p_discordant, difference, target, alpha)
    except ValueError as exc:
        raise InputError(f"--difference {difference:g} with --p-discordant {p_discordant:g}: {exc}") from None
    given = f"discordance {p_discordant:g}, difference {difference:g}"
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
