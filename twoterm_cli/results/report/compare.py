"""Matched comparisons as the tables print and export them: p, discordant counts, MDD, paired difference.

A p-value alone cannot tell "no difference" from "too few episodes to see
one", so every comparison carries its discordant counts (b, c) and the
minimum detectable difference (MDD): the smallest difference of the two
rates that McNemar's exact test would detect with 80% power on the same
number of matched episodes, at the discordance rate (b + c) / n observed. Beside them stands the paired
difference of the two rates (this arm minus the reference) with its 95%
interval: Newcombe's hybrid score interval for paired proportions
(:func:`twoterm_cli.results.stats.paired_difference_interval`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Mapping

from ..stats import Paired, matched_episodes_needed, min_detectable_difference, paired, wilson

POWER = 0.8
ALPHA = 0.05
#: The MDD of a comparison on which no difference is detectable at all (a value, distinct from "not applicable").
MDD_NONE = "none"
#: A difference every table is checked against: when n cannot reach it at all, the table says so.
CHECK_DIFFERENCE = 0.1


@functools.lru_cache(maxsize=4096)
def mdd(n: int, discordant: int) -> float | None:
    """Return the MDD at 80% power for ``n`` matched pairs of which ``discordant`` differ (None: none detectable)."""
    if n <= 0 or discordant <= 0:
        return None
    return min_detectable_difference(n, discordant / n, POWER, ALPHA)


@functools.lru_cache(maxsize=16)
def pairs_needed_for(difference: float = CHECK_DIFFERENCE) -> int:
    """Return the fewest matched pairs at which any McNemar exact test can detect ``difference`` with 80% power.

    The best case for the test: every discordant pair goes one way, so the
    discordance rate equals the difference.
    """
    return matched_episodes_needed(difference, difference, POWER, ALPHA)


def power_note(n: int) -> str | None:
    """Return the table's one-line warning when ``n`` matched episodes cannot detect a 0.1 difference, else None."""
    need = pairs_needed_for(CHECK_DIFFERENCE)
    if n >= need:
        return None
    return (f"n = {n} matched episodes is too few for any test to detect a difference of {CHECK_DIFFERENCE:g} "
            f"with {POWER:.0%} power (that needs at least {need}): read 'no significant difference' as 'not measured'")


@dataclass(frozen=True)
class Comparison:
    """One McNemar comparison of an outcome between a reference arm and an arm, on matched seeds."""

    result: Paired

    @property
    def mdd(self) -> float | None:
        return mdd(self.result.pairs, self.result.b + self.result.c)

    def p_cell(self, row_n: int | None = None) -> str:
        """Return "p (b/c)" for the tables; with the pairs appended when they are not the row's ``row_n``."""
        r = self.result
        if not r.pairs:
            return "no shared seed"
        n = "" if row_n is None or row_n == r.pairs else f"; n = {r.pairs}"
        return f"{pval(r.p)} ({r.b}/{r.c}{n})"

    def mdd_cell(self) -> str:
        if not self.result.pairs:
            return "--"
        m = self.mdd
        return MDD_NONE if m is None else f"{m:.3f}"

    @property
    def interval(self) -> tuple[float, float] | None:
        """Return the 95% interval of the paired difference (this arm minus the reference)."""
        return self.result.interval(1 - ALPHA)

    def diff_cell(self) -> str:
        """Return "d [lo, hi]": the paired difference and its 95% interval."""
        ci = self.interval
        if ci is None:
            return "--"
        return f"{signed(self.result.difference)} [{signed(ci[0])}, {signed(ci[1])}]"

    def record(self, name: str) -> dict:
        """Return the CSV columns n_, p_, b_, c_, mdd_, d_, d_lo_, d_hi_<name>.

        ``n_<name>``: the pairs this comparison used (every seed its two arms
        share). ``mdd_<name>`` is a number, "none" (:data:`MDD_NONE`: on these
        pairs no difference is detectable at the observed discordance), or
        empty where it does not apply (no comparison, or no shared seed).
        """
        r = self.result
        if not r.pairs:
            return {**empty_record(name), f"n_{name}": 0}
        ci = self.interval or (None, None)
        m = self.mdd
        return {f"n_{name}": r.pairs, f"p_{name}": r.p, f"b_{name}": r.b, f"c_{name}": r.c,
                f"mdd_{name}": MDD_NONE if m is None else m,
                f"d_{name}": r.difference, f"d_lo_{name}": ci[0], f"d_hi_{name}": ci[1]}


def compare(ref: Mapping[int, bool] | None, arm: Mapping[int, bool]) -> Comparison | None:
    """Return the comparison of ``arm`` against ``ref`` by seed (None without a reference)."""
    return None if ref is None else Comparison(paired(ref, arm))


def cells(c: Comparison | None, row_n: int | None = None) -> list[str]:
    """Return the three cells of a comparison (p with b/c, MDD, difference with its interval); "--" for none.

    ``row_n``: the row's n; a comparison on another number of pairs says its own in the p cell.
    """
    return ["--", "--", "--"] if c is None else [c.p_cell(row_n), c.mdd_cell(), c.diff_cell()]


def columns(what: str, mdd: str = "MDD", diff: str = "d") -> list[str]:
    """Return the three column headers of a comparison: "p <what> (b/c)", the MDD's and the difference's."""
    return [f"p {what} (b/c)", mdd, f"{diff} [95% CI]"]


def empty_record(name: str) -> dict:
    return {f"n_{name}": None, f"p_{name}": None, f"b_{name}": None, f"c_{name}": None, f"mdd_{name}": None,
            f"d_{name}": None, f"d_lo_{name}": None, f"d_hi_{name}": None}


def record(name: str, c: Comparison | None) -> dict:
    return empty_record(name) if c is None else c.record(name)


def outcome(name: str, k: int, n: int) -> dict:
    """Return the CSV columns of one rate: <name>_k, <name>_n, <name>, <name>_lo, <name>_hi (95% Wilson)."""
    lo, hi = wilson(k, n) if n else (None, None)
    return {f"{name}_k": k, f"{name}_n": n, name: k / n if n else None, f"{name}_lo": lo, f"{name}_hi": hi}


MDD_NOTE = ("p (b/c): McNemar exact p and the discordant pairs, b where only the reference had the outcome, c where only "
            "this arm did, on every seed the two arms share (\"; n = 48\" after b/c: a comparison on other pairs than "
            "the row's n); MDD: smallest difference detectable with 80% power on these n pairs at the observed "
            "discordance (b + c)/n (none: no difference is detectable at that discordance; --: no comparison); "
            "d [95% CI]: this arm's rate minus the reference's on the matched pairs, (c - b)/n, with Newcombe's hybrid "
            "score interval for paired proportions (Newcombe 1998, method 10)")


def signed(x: float) -> str:
    """Return a signed rate difference at the tables' three decimals."""
    return f"{x:+.3f}"


def pval(p: float | None) -> str:
    if p is None or p != p:
        return "--"
    if p < 1e-3:
        return f"{p:.1e}"
    return f"{p:.3f}"


def _decimals(v: float) -> int:
    """Return one decimal from 0.1 up, and two significant digits below (0.054, 0.020).

    Decided on ``v`` rounded to two significant digits, so that 0.0999 reads
    0.1 as 0.1 does (never "0.100" beside "0.1") and 0.00999 reads 0.010.
    """
    if v == 0:
        return 1
    a = abs(v)
    r = float(f"{a:.2g}")
    if r >= 0.1:
        return 1
    return max(1, 1 - math.floor(math.log10(r)))


def pct(x: float | None) -> str:
    """Return a percentage with enough decimals that a nonzero rate never reads 0.0% (one step in thousands: 0.020%)."""
    if x is None or x != x:
        return "--"
    v = 100 * x
    return f"{v:.{_decimals(v)}f}%"


def pp(x: float) -> str:
    """Return a signed percentage-point difference, as precise as :func:`pct`."""
    return f"{x:+.{_decimals(x)}f}"
