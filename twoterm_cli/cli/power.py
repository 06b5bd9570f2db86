"""twoterm power: the matched episodes McNemar's exact test needs to detect a difference."""

from __future__ import annotations

import math
from typing import Annotated

import typer

from ..errors import InputError
from ..stats import matched_episodes_needed, mcnemar_power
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
    """
    _rate(p_discordant, "--p-discordant", low_open=True)
    _rate(difference, "--difference", low_open=True)
    if not 0 < alpha < 1:
        raise InputError(f"--alpha must lie in (0, 1), got {alpha:g}")
    if not 0 < target < 1:
        raise InputError(f"--power must lie in (0, 1), got {target:g}")
    try:
        n = matched_episodes_needed(p_discordant, difference, target, alpha)
    except ValueError as exc:
        raise InputError(f"--difference {difference:g} with --p-discordant {p_discordant:g}: {exc}") from None
    if n is None:
        raise InputError(f"no number of matched episodes up to 1000000 reaches power {target:g}")
    got = mcnemar_power(n, p_discordant, difference, alpha)
    say(f"{n} matched episodes (power {got:.3f} at alpha {alpha:g}, two-sided McNemar exact test; "
        f"discordance {p_discordant:g}, difference {difference:g})")
