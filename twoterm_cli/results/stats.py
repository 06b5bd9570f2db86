"""Statistics on matched seeds: McNemar's exact test, paired comparisons, Wilson intervals.

The paired difference of two rates gets Newcombe's hybrid score interval for
paired proportions (Newcombe 1998, Statistics in Medicine 17:2635, method 10;
the "square-and-add" interval of Fagerland, Lydersen & Laake, Statistical
Analysis of Contingency Tables, ch. 8): the Wilson intervals of the two rates
combined with the estimated correlation of the paired outcomes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

# scipy and statsmodels are imported in the functions that use them: together
# they take about a second to load, and `twoterm power` needs only scipy.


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
    from scipy.stats import binomtest

    return float(binomtest(min(b, c), n, 0.5, alternative="two-sided").pvalue)


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Return the Wilson score interval (low, high) for k successes in n trials.

    At k = 0 the low bound is exactly 0 and at k = n the high bound exactly 1
    (the score interval's closed form); statsmodels' arithmetic leaves a few
    1e-17 there, which a CSV would print as 2.8e-17.
    """
    if n <= 0:
        return (0.0, 1.0)
    from statsmodels.stats.proportion import proportion_confint

    lo, hi = proportion_confint(k, n, alpha=1 - level, method="wilson")
    return (0.0 if k <= 0 else float(lo)), (1.0 if k >= n else float(hi))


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

    @property
    def both(self) -> int:
        """Return the pairs in which both arms had the outcome."""
        return round(self.rate_a * self.pairs) - self.b if self.pairs else 0

    def interval(self, level: float = 0.95) -> tuple[float, float] | None:
        """Return Newcombe's method-10 interval for rate_b - rate_a (None without pairs)."""
        if not self.pairs:
            return None
        both = self.both
        return paired_difference_interval(both, self.b, self.c, self.pairs - both - self.b - self.c, level)


def paired_difference_interval(both: int, b: int, c: int, neither: int, level: float = 0.95) -> tuple[float, float]:
    """Return Newcombe's hybrid score interval (method 10) for P(B) - P(A) from a paired 2x2 table.

    ``both``: pairs where A and B had the outcome; ``b``: only A; ``c``: only B;
    ``neither``. Each rate's Wilson interval is combined with the correlation
    phi of the paired outcomes, estimated with Newcombe's continuity
    correction: (AD - BC - n/2) / sqrt(margins) when AD - BC > n/2, 0 when
    0 <= AD - BC <= n/2, (AD - BC) / sqrt(margins) below 0, and 0 when a
    margin is empty.
    """
    cells = [int(x) for x in (both, b, c, neither)]
    if min(cells) < 0:
        raise ValueError(f"paired counts must be >= 0, got {cells}")
    both, b, c, neither = cells
    n = both + b + c + neither
    if n == 0:
        raise ValueError("a paired difference needs at least one pair")
    ka, kb = both + b, both + c  # A's and B's outcomes
    pa, pb = ka / n, kb / n
    la, ua = wilson(ka, n, level)
    lb, ub = wilson(kb, n, level)
    margins = ka * (n - ka) * kb * (n - kb)
    phi = 0.0
    if margins:
        cross = both * neither - b * c
        if cross > n / 2:
            phi = (cross - n / 2) / margins ** 0.5
        elif cross < 0:
            phi = cross / margins ** 0.5
    d = pb - pa
    lo = d - ((pb - lb) ** 2 - 2 * phi * (pb - lb) * (ua - pa) + (ua - pa) ** 2) ** 0.5
    hi = d + ((ub - pb) ** 2 - 2 * phi * (ub - pb) * (pa - la) + (pa - la) ** 2) ** 0.5
    return max(-1.0, lo), min(1.0, hi)


def paired(a: Mapping[int, bool], b: Mapping[int, bool]) -> Paired:
    """Return the McNemar comparison of outcomes by seed, on the seeds both arms have."""
    seeds = sorted(set(a) & set(b))
    n = len(seeds)
    bb = sum(1 for s in seeds if a[s] and not b[s])
    cc = sum(1 for s in seeds if not a[s] and b[s])
    ra = sum(bool(a[s]) for s in seeds) / n if n else float("nan")
    rb = sum(bool(b[s]) for s in seeds) / n if n else float("nan")
    return Paired(n, bb, cc, mcnemar_exact(bb, cc), ra, rb)


# Power of McNemar's exact test.
#
# Matched pairs fall into four cells; only the discordant ones carry the
# comparison. With discordance rate p_d = P(A != B) and difference
# D = P(B) - P(A) = p01 - p10, the number of discordant pairs is
# K ~ Binomial(n, p_d) and, given K = k, the pairs going B's way are
# Binomial(k, q) with q = (p_d + D) / (2 p_d). The exact test rejects when
# min(b, c) <= crit(k), the largest count whose two-sided tail 2 P(X <= c)
# under Binomial(k, 1/2) is <= alpha. Power is the exact sum over k.

#: A two-sided exact p-value equal to alpha counts as significant (scipy's binomtest compares with the same slack).
_P_TOL = 1e-9


def _crit(kmax: int, alpha: float):
    """Return crit[k] for k = 0..kmax: the largest c with 2 P(Bin(k, 1/2) <= c) <= alpha, or -1 when none."""
    import numpy as np
    from scipy.stats import binom

    k = np.arange(kmax + 1)
    half = alpha / 2 * (1 + _P_TOL)
    c0 = binom.ppf(half, k, 0.5)  # smallest c with P(X <= c) >= alpha/2
    c0 = np.where(np.isnan(c0), -1, c0).astype(int)
    crit = np.where(binom.cdf(c0, k, 0.5) <= half, c0, c0 - 1)
    crit[0] = -1  # no discordant pair: p = 1
    return crit


def _reject_given_k(kmax: int, q: float, alpha: float):
    """Return, for k = 0..kmax discordant pairs, the probability that the exact test rejects when a pair goes B's way w.p. q."""
    import numpy as np
    from scipy.stats import binom

    k = np.arange(kmax + 1)
    crit = _crit(kmax, alpha)
    lo = binom.cdf(crit, k, q)  # c <= crit: few pairs B's way
    hi = binom.sf(k - crit - 1, k, q)  # c >= k - crit: many pairs B's way
    g = np.where(crit >= 0, lo + hi, 0.0)
    return np.clip(g, 0.0, 1.0)


def _check_power_args(p_discordant: float, difference: float, alpha: float) -> float:
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha!r}")
    if not 0 <= p_discordant <= 1:
        raise ValueError(f"the discordance rate must lie in [0, 1], got {p_discordant!r}")
    d = abs(float(difference))
    if d > p_discordant + 1e-12:
        raise ValueError(f"a difference of {d:g} needs a discordance rate of at least {d:g} (got {p_discordant:g}): "
                         "every pair that differs counts towards both")
    return min(d, p_discordant)


def mcnemar_power(n: int, p_discordant: float, difference: float, alpha: float = 0.05) -> float:
    """Return the exact power of the two-sided McNemar exact test on ``n`` matched pairs.

    ``p_discordant`` is the probability that a pair's outcomes differ and
    ``difference`` the true difference of the two rates (its sign does not
    matter: the test is two-sided).
    """
    import numpy as np
    from scipy.stats import binom

    d = _check_power_args(p_discordant, difference, alpha)
    n = int(n)
    if n <= 0 or p_discordant == 0:
        return 0.0
    q = (p_discordant + d) / (2 * p_discordant)
    g = _reject_given_k(n, q, alpha)
    k = np.arange(n + 1)
    return float(np.clip(np.sum(binom.pmf(k, n, p_discordant) * g), 0.0, 1.0))


def min_detectable_difference(n: int, p_discordant: float | None = None, power: float = 0.8,
                              alpha: float = 0.05) -> float | None:
    """Return the smallest difference McNemar's exact test detects with ``power`` on ``n`` matched pairs.

    At a given discordance rate the difference can be at most that rate; None
    means no difference up to it reaches the power. ``p_discordant=None``
    gives the best case over all discordance rates (every discordant pair
    going one way, p_d = difference): no comparison on ``n`` pairs does better.
    Bisection to 1e-4 (power grows with the difference at a fixed rate).
    """
    if not 0 < power < 1:
        raise ValueError(f"power must lie in (0, 1), got {power!r}")
    n = int(n)
    if n <= 0:
        return None

    def pw(d: float) -> float:
        return mcnemar_power(n, d if p_discordant is None else p_discordant, d, alpha)

    top = 1.0 if p_discordant is None else float(p_discordant)
    if top <= 0 or pw(top) < power:
        return None
    lo, hi = 0.0, top
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        if pw(mid) >= power:
            hi = mid
        else:
            lo = mid
    return hi


def normal_sample_size(p_discordant: float, difference: float, power: float = 0.8, alpha: float = 0.05) -> float:
    """Return Connor's (1987) normal approximation to the matched pairs McNemar's test needs (a float; may be inf).

    n = (z_{alpha/2} sqrt(p_d) + z_power sqrt(p_d - D^2))^2 / D^2, computed as
    the square of a ratio so that D^2 never underflows; a closed form, so it
    answers at once for any input. The exact test is a little more
    conservative: its first n reaching the power lies near, usually above.
    """
    import math

    from scipy.stats import norm

    d = _check_power_args(p_discordant, difference, alpha)
    if not 0 < power < 1:
        raise ValueError(f"power must lie in (0, 1), got {power!r}")
    if d == 0 or p_discordant == 0:
        return math.inf
    za, zb = float(norm.isf(alpha / 2)), float(norm.ppf(power))
    root = (za * math.sqrt(p_discordant) + zb * math.sqrt(max(p_discordant - d * d, 0.0))) / d
    if root <= 0:
        return 1.0
    try:
        return max(1.0, root * root)
    except OverflowError:
        return math.inf


def matched_episodes_needed(p_discordant: float, difference: float, power: float = 0.8, alpha: float = 0.05,
                            n_max: int = 1_000_000) -> int | None:
    """Return the smallest number of matched pairs at which McNemar's exact test reaches ``power`` (None past ``n_max``).

    The exact test's power saws up and down with n (the discrete rejection
    region); this is the first n that reaches the target. It walks n = 1, 2,
    ... carrying the distribution of the discordant count from one n to the
    next (Bin(n+1, p) = Bin(n, p) + Bernoulli(p)), over the part of it that
    holds all but 1e-18 of the mass: the cost grows as n^1.5, so callers that
    must answer at once bound ``n_max`` (:func:`sample_size` does).
    """
    import numpy as np

    d = _check_power_args(p_discordant, difference, alpha)
    if not 0 < power < 1:
        raise ValueError(f"power must lie in (0, 1), got {power!r}")
    if d == 0 or p_discordant == 0:
        return None
    p = float(p_discordant)
    q = (p + d) / (2 * p)
    kmax = 64
    g = _reject_given_k(kmax, q, alpha)
    pmf, lo = np.array([1.0]), 0  # P(K = lo + i) for n = 0
    tiny = 1e-18
    for n in range(1, int(n_max) + 1):
        nxt = np.empty(len(pmf) + 1)
        nxt[:-1] = pmf * (1 - p)
        nxt[-1] = 0.0
        nxt[1:] += pmf * p
        # Drop the tails that hold less than 1e-18 each (the power is a sum of probabilities <= 1).
        keep = np.flatnonzero(nxt > tiny)
        a, b = int(keep[0]), int(keep[-1]) + 1
        pmf, lo = nxt[a:b], lo + a
        hi = lo + len(pmf)
        if hi > kmax:
            kmax = max(2 * kmax, hi)
            g = _reject_given_k(kmax, q, alpha)
        got = float(pmf @ g[lo:hi])
        # The walk's sum agrees with mcnemar_power to ~1e-12; decide a near tie by the direct sum.
        if got >= power - 1e-9 and (got >= power + 1e-9 or mcnemar_power(n, p, d, alpha) >= power):
            return n
    return None


#: The largest normal-approximation n at which :func:`sample_size` searches the exact test's first n (a fraction of a
#: second); above it the answer is the normal approximation, said so.
EXACT_SCAN_MAX = 5_000
#: Above this many matched pairs :func:`sample_size` says "more than" instead of a number no study could run.
SAMPLE_SIZE_CAP = 10**12


@dataclass(frozen=True)
class SampleSize:
    """How many matched pairs a McNemar comparison needs: the exact test's first n, or the normal approximation."""

    #: The exact test's first n reaching the power, or the approximation rounded up; None above :data:`SAMPLE_SIZE_CAP`.
    n: int | None
    #: Whether ``n`` is the exact test's (else the normal approximation's).
    exact: bool
    #: Connor's normal approximation (a float; inf when it overflows).
    approximate: float


def sample_size(p_discordant: float, difference: float, power: float = 0.8, alpha: float = 0.05) -> SampleSize:
    """Return the matched pairs needed, in bounded time for any valid input.

    The normal approximation brackets n first (a closed form); when it is at
    most :data:`EXACT_SCAN_MAX` the exact test's first n is searched (up to
    three times the approximation), else the approximation is the answer.
    """
    import math

    approx = normal_sample_size(p_discordant, difference, power, alpha)
    if approx <= EXACT_SCAN_MAX:
        n = matched_episodes_needed(p_discordant, difference, power, alpha, n_max=int(3 * approx) + 200)
        if n is not None:
            return SampleSize(n, True, approx)
    if approx > SAMPLE_SIZE_CAP:
        return SampleSize(None, False, approx)
    return SampleSize(int(math.ceil(approx)), False, approx)
