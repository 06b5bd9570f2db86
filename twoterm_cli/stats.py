"""Statistics on matched seeds: McNemar's exact test, paired comparisons, Wilson intervals."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from scipy.stats import binomtest
from statsmodels.stats.proportion import proportion_confint


def mcnemar_exact(b: int, c: int) -> float:
    """Return the two-sided exact McNemar p-value for discordant counts b and c.

    Under the null each discordant pair is equally likely to go either way,
    so min(b, c) is Binomial(b + c, 1/2); with no discordant pairs p = 1.
    """
    b, c = int(b), int(c)
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    return float(binomtest(min(b, c), n, 0.5, alternative="two-sided").pvalue)


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Return the Wilson score interval (low, high) for k successes in n trials."""
    if n <= 0:
        return (0.0, 1.0)
    lo, hi = proportion_confint(k, n, alpha=1 - level, method="wilson")
    return float(lo), float(hi)


@dataclass(frozen=True)
class Paired:
    """A matched-seed comparison of one binary outcome between arms A and B."""

    pairs: int  # seeds both arms have
    b: int  # A true, B false
    c: int  # A false, B true
    p: float  # McNemar exact p
    rate_a: float
    rate_b: float

    @property
    def difference(self) -> float:
        """Return rate_b - rate_a."""
        return self.rate_b - self.rate_a


def paired(a: Mapping[int, bool], b: Mapping[int, bool]) -> Paired:
    """Return the McNemar comparison of outcomes by seed, on the seeds both arms have."""
    seeds = sorted(set(a) & set(b))
    n = len(seeds)
    bb = sum(1 for s in seeds if a[s] and not b[s])
    cc = sum(1 for s in seeds if not a[s] and b[s])
    ra = sum(bool(a[s]) for s in seeds) / n if n else float("nan")
    rb = sum(bool(b[s]) for s in seeds) / n if n else float("nan")
    return Paired(n, bb, cc, mcnemar_exact(bb, cc), ra, rb)
