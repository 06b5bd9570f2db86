"""Fallbacks: what the filter executes when the predicate rejects the policy's translation.

Every fallback receives the commanded action and an :class:`Oracle` that
returns the forecast slack of candidate translations, and returns the
executed action plus a :class:`FallbackRecord`. Only the translation (the
first three entries) is changed; rotation and gripper pass through.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Callable, ClassVar, Protocol

import numpy as np

from .params import Declared, param
from .registry import register_fallback

# The 26 neighbours of the origin on a cube grid, as unit directions: a fixed,
# symmetric candidate set, so retreat does not depend on the command's direction.
_GRID = np.array(
    [(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)],
    dtype=float,
)
_DIRECTIONS = _GRID / np.linalg.norm(_GRID, axis=1, keepdims=True)
_AXES = np.vstack([np.eye(3), -np.eye(3)])


class Oracle(Protocol):
    """Forecast slack of candidate translations; counts the geometry queries it makes."""

    def __call__(self, translations: np.ndarray) -> np.ndarray:
        """Return (C,) slacks of translations (C, 3), clipped to the action limit first."""
        ...

    def current(self) -> float:
        """Return the slack of the current state (payload not displaced)."""
        ...

    def clip(self, translations: np.ndarray) -> np.ndarray:
        """Return translations clipped to the action limit."""
        ...


@dataclass(frozen=True)
class FallbackRecord:
    """What a fallback did at one rejected step."""

    fallback: str
    slack_before: float  # slack of the commanded translation (<= 0: it was rejected)
    slack_after: float  # slack of the executed translation
    held: bool  # nothing admissible was found (or hold was the strategy): translation removed
    no_direction: bool = False  # barrier projection: no correction met the required slack
    candidates: int = 0  # candidate translations evaluated


class FallbackBase(Declared, abc.ABC):
    """Base of every fallback: a frozen dataclass whose declared fields are its parameters.

    A fallback is ``@register_fallback(label, ...)`` on a subclass that is a
    ``@dataclass(frozen=True)``, with a ``name`` ClassVar (the stored name),
    its parameters declared with :func:`~twoterm_cli.filter.params.param`
    (type, unit, range, help; validated on construction) and
    ``__call__(action, oracle, slack_u) -> (action, FallbackRecord)``. From
    the declaration come the command line's ``--fallback-param`` values, the
    study file's ``fallback_params``, the stored identity (``params()``,
    defaults included), the report label and CSV columns, and help text.
    """

    @abc.abstractmethod
    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        """Return the fallback's action for the filtered ``action`` and what it did."""


def _with_translation(action: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = action.copy()
    out[:3] = u
    return out


def _gradient(oracle: Oracle, at: np.ndarray, eps: float) -> tuple[np.ndarray, float, np.ndarray]:
    """Return (gradient, its norm, the six probe slacks) of the slack at translation ``at``.

    Central differences over the six axis directions in one batched query.
    The probes are clipped to the action limit like every candidate, so the
    difference is divided by the distance the clipped probes actually span
    (a command at the limit gets a one-sided difference, not a halved one).
    The slack is a min/max of clearances, so this is a subgradient estimate.
    """
    probes = oracle.clip(at[None, :] + eps * _AXES)
    s = oracle(probes)
    span = probes[:3] - probes[3:]
    width = span[np.arange(3), np.arange(3)]
    g = np.where(width > 0.0, (s[:3] - s[3:]) / np.where(width > 0.0, width, 1.0), 0.0)
    return g, float(np.sqrt(g @ g)), s


def escape_direction(oracle: Oracle, at: np.ndarray, eps: float = 0.05) -> np.ndarray:
    """Return the unit direction of steepest slack increase at translation ``at`` (zeros if flat)."""
    g, n, _ = _gradient(oracle, at, eps)
    return g / n if n > 1e-9 else np.zeros(3)


def retreat_points(u: np.ndarray, oracle: Oracle, min_speed: float, escape: np.ndarray | None = None) -> np.ndarray:
    """Return (C, 3) retreat candidates: escape direction, then the 26 grid directions, at retreat speed."""
    speed = max(float(np.sqrt(u @ u)), min_speed)
    e = escape_direction(oracle, np.zeros(3)) if escape is None else escape
    dirs = _DIRECTIONS if not e.any() else np.concatenate([e[None, :], _DIRECTIONS])
    return oracle.clip(speed * dirs)


@register_fallback("hold", help="remove the commanded translation")
@dataclass(frozen=True)
class Hold(FallbackBase):
    """Remove the commanded translation; rotation and gripper pass through."""

    name: ClassVar[str] = "hold"

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        return _hold(self.name, action, oracle, slack_u, 0)


def _first_admissible(name: str, action: np.ndarray, oracle: Oracle, slack_u: float,
                      cands: np.ndarray) -> tuple[np.ndarray, FallbackRecord]:
    """Execute the first admissible of the ordered candidates (one batched query); hold if none is."""
    s = oracle(cands)
    ok = np.flatnonzero(s > 0.0)
    if ok.size:
        i = int(ok[0])
        rec = FallbackRecord(name, slack_u, float(s[i]), held=False, candidates=len(cands))
        return _with_translation(action, cands[i]), rec
    return _hold(name, action, oracle, slack_u, len(cands))


def _hold(name: str, action: np.ndarray, oracle: Oracle, slack_u: float, n: int, **kw) -> tuple[np.ndarray, FallbackRecord]:
    zero = np.zeros(3)
    after = float(oracle(zero[None])[0])
    return _with_translation(action, zero), FallbackRecord(name, slack_u, after, held=True, candidates=n + 1, **kw)


@register_fallback("retreat", help="the admissible direction of largest slack, away from the constraint")
@dataclass(frozen=True)
class Retreat(FallbackBase):
    """Among candidate directions, execute the admissible one with the largest slack.

    Candidates are the escape direction (steepest slack increase from the
    current pose) followed by 26 fixed grid directions, each at speed
    ``max(|u|, min_speed)`` so the payload actually moves away from the
    active constraint. Ties go to the earlier candidate. Holds if none is admissible.
    """

    min_speed: float = param(0.3, unit="action units per step", low=0.0, low_open=True,
                             help="the slowest retreat, as a command norm")
    name: ClassVar[str] = "retreat"

    def candidates(self, u: np.ndarray, oracle: Oracle) -> np.ndarray:
        """Return the (C, 3) candidate translations for command ``u``."""
        return retreat_points(u, oracle, self.min_speed)

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        u = action[:3]
        cands = self.candidates(u, oracle)
        s = oracle(cands)
        best = int(np.argmax(s))
        if s[best] > 0.0:
            rec = FallbackRecord(self.name, slack_u, float(s[best]), held=False, candidates=len(cands))
            return _with_translation(action, cands[best]), rec
        return _hold(self.name, action, oracle, slack_u, len(cands))


@register_fallback("barrier projection", aliases=("barrier",), help="the closest correction meeting (1 - alpha) of the slack")
@dataclass(frozen=True)
class BarrierProjection(FallbackBase):
    """Approximate ``min |u' - u|^2 s.t. h(u') >= (1 - alpha) h0`` by linearisation and bisection.

    h0 is the slack of the current state (the zero command's forecast) and
    r = (1 - alpha) h0 the required slack. h is linearised at u (central
    differences, :func:`_gradient`) and u is projected along the gradient
    onto the linearised constraint ``h(u) + g.(u' - u) >= r+``, where r+ is
    ``target_floor`` above max(r, 0) so the projected point is strictly
    admissible despite rounding and curvature. The projected point p is
    checked on the true forecast. If it is admissible and meets r, the
    segment from u to p is bisected (batched: ``bisections`` rounds of 16
    points) for the point closest to u that still meets it. If not, h is
    re-linearised at p and p is projected again, up to ``iterations``
    linearisations in all (h is a min/max of clearances, so the first
    linearisation can follow the wrong face). If none succeeds, the filter
    holds and the record says ``no_direction``.
    """

    alpha: float = param(0.5, low=0.0, low_open=True, high=1.0, alias="alpha", headline=True,
                         help="share of the slack a correction may use")
    iterations: int = param(3, low=1, high=20, alias="barrier_iterations",
                            help="linearisations tried before it holds (1: only at the command)")
    eps: float = param(0.05, low=0.0, low_open=True, unit="action units", help="central-difference step of the gradient")
    bisections: int = param(2, low=0, high=20, help="rounds of 16-point bisection towards the command")
    target_floor: float = param(1e-4, low=0.0, unit="metres", help="how far the linear target lies above the required slack")
    name: ClassVar[str] = "barrier_projection"
    _GRID_POINTS: ClassVar[int] = 16

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        u = action[:3]
        h0 = float(oracle(_ZERO)[0])
        required = (1.0 - self.alpha) * h0
        target = max(required, 0.0) + self.target_floor
        n = 1

        def meets(s: np.ndarray) -> np.ndarray:
            # The corrected action must also be admissible, even when h0 <= 0.
            return (s >= required) & (s > 0.0)

        at, h_at = u, slack_u
        for _ in range(self.iterations):
            g, gn, _ = _gradient(oracle, at, self.eps)
            n += 6
            if gn < 1e-9:
                break  # flat: the linearisation gives no correction direction
            # The linearisation at `at`, h(at) + g.(x - at) >= target, projected along g.
            p = oracle.clip((at + ((target - h_at) / (gn * gn)) * g)[None, :])[0]
            h_p = float(oracle(p[None, :])[0])
            n += 1
            if meets(np.array([h_p]))[0]:
                best, best_s, n_b = self._bisect(oracle, u, p, h_p, meets)
                rec = FallbackRecord(self.name, slack_u, best_s, held=False, candidates=n + n_b)
                return _with_translation(action, best), rec
            at, h_at = p, h_p
        return _hold(self.name, action, oracle, slack_u, n, no_direction=True)

    def _bisect(self, oracle: Oracle, u: np.ndarray, p: np.ndarray, h_p: float, meets) -> tuple[np.ndarray, float, int]:
        """Return (point, slack, queries): the point nearest u on the segment u -> p that still meets."""
        d = p - u
        lo, hi, best, best_s, n = 0.0, 1.0, p, h_p, 0
        for _ in range(self.bisections):
            t = lo + (hi - lo) * _BISECT
            pts = u[None, :] + t[:, None] * d[None, :]
            st = oracle(pts)
            n += len(pts)
            good = np.flatnonzero(meets(st))
            if not good.size:
                lo = float(t[-1])
                continue
            k = int(good[0])
            hi, best, best_s = float(t[k]), pts[k], float(st[k])
            lo = float(t[k - 1]) if k > 0 else lo
        return best, best_s, n


# Constant candidate offsets, built once: the per-step path avoids rebuilding them.
_ZERO = np.zeros((1, 3))
# Bisection points in (0, 1): t = 1 (the projected point itself) is already known to meet.
_BISECT = np.arange(1, BarrierProjection._GRID_POINTS) / BarrierProjection._GRID_POINTS


def _boundary_scale(oracle: Oracle, u: np.ndarray, grid: np.ndarray, ok: np.ndarray) -> float:
    """Return the largest scale s in [0, 1] with s * u admissible up to the first rejection.

    ``ok`` is admissibility on ``grid`` (scales in (0, 1]); one more round
    refines the crossing on the same grid between its neighbours.
    """
    if ok.all():
        return float(grid[-1])
    i = int(np.argmin(ok))
    lo = float(grid[i - 1]) if i > 0 else 0.0
    scales = lo + (float(grid[i]) - lo) * grid
    ok2 = oracle(scales[:, None] * u[None, :]) > 0.0
    if ok2.all():
        return float(scales[-1])
    j = int(np.argmin(ok2))
    return float(scales[j - 1]) if j > 0 else lo


@register_fallback("sampled search", aliases=("search",), help="the first admissible candidate, by deviation from the command")
@dataclass(frozen=True)
class SampledSearch(FallbackBase):
    """Execute the first admissible candidate of a fixed set, ordered by deviation from u.

    The set: scaled commands ``f * s * u`` for f = 1, 1/2, 1/4, where s is the
    scale that closes half the gap to the constraint boundary along u (or,
    with ``to_boundary``, reaches the boundary; the gap is located by two
    rounds of a 16-point grid over scales of u); blends
    ``(1 - b) u + b |u| e`` for b = 1/4, 1/2, 3/4 with the escape direction e
    (steepest slack increase from the current pose); and the escape
    direction at the command's speed, ``|u| e``. The set is sorted by
    deviation ``|c - u|`` (stable, so ties keep that order) and the first
    admissible candidate runs. Holds if none is admissible.
    """

    to_boundary: bool = param(False, alias="search_to_boundary", label="to boundary",
                              help="scaled commands reach the boundary instead of half way")
    name: ClassVar[str] = "sampled_search"
    _BLENDS: ClassVar[tuple[float, ...]] = (0.25, 0.5, 0.75, 1.0)  # 1.0: the escape direction itself
    _SCALES: ClassVar[tuple[float, ...]] = (1.0, 0.5, 0.25)
    _GAP_GRID: ClassVar[np.ndarray] = np.linspace(0.0, 1.0, 17)[1:]
    _EPS: ClassVar[float] = 0.05

    def candidates(self, u: np.ndarray, oracle: Oracle, slack_u: float) -> np.ndarray:
        """Return the (C, 3) candidates for command ``u``, sorted by deviation from ``u``."""
        # The gap: how far along u the forecast stays admissible. The first grid
        # round shares one batched query with the escape-direction probes.
        grid = self._GAP_GRID
        first = oracle(np.concatenate([grid[:, None] * u[None, :], self._EPS * _AXES]))
        probe = first[len(grid):]
        g = (probe[:3] - probe[3:]) / (2.0 * self._EPS)
        gn = float(np.sqrt(g @ g))
        s_b = _boundary_scale(oracle, u, grid, first[: len(grid)] > 0.0)
        s = s_b if self.to_boundary else 0.5 * s_b
        parts = [np.array(self._SCALES)[:, None] * (s * u)[None, :]]
        speed = float(np.sqrt(u @ u))
        if speed > 0.0 and gn > 1e-9:
            b = np.array(self._BLENDS)[:, None]
            parts.append((1.0 - b) * u[None, :] + b * (speed / gn) * g[None, :])
        cands = oracle.clip(np.concatenate(parts))
        diff = cands - u[None, :]
        return cands[np.argsort(np.einsum("ij,ij->i", diff, diff), kind="stable")]

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        u = action[:3]
        cands = self.candidates(u, oracle, slack_u)
        return _first_admissible(self.name, action, oracle, slack_u, cands)


@register_fallback("slow down", aliases=("slow",), help="the command scaled down by factor, then factor squared, ...")
@dataclass(frozen=True)
class SlowDown(FallbackBase):
    """Execute the command slowed down: the first admissible of ``factor**k * u`` for k = 1..4.

    The direction is the policy's own; only the speed drops, by ``factor``
    per try (one batched query of the four candidates). Holds if none is
    admissible. A gentler correction than hold for a policy that approaches
    a terminal too fast, blind to a constraint that any speed along u violates.
    """

    factor: float = param(0.5, low=0.0, high=1.0, low_open=True, high_open=True,
                          help="the speed kept at each try, a share of the command's")
    name: ClassVar[str] = "slow_down"
    _TRIES: ClassVar[int] = 4

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        u = action[:3]
        cands = oracle.clip(self.factor ** np.arange(1, self._TRIES + 1)[:, None] * u[None, :])
        return _first_admissible(self.name, action, oracle, slack_u, cands)


Fallback = Callable[[np.ndarray, Oracle, float], tuple[np.ndarray, FallbackRecord]]


def hold() -> Hold:
    """Return the hold fallback."""
    return Hold()


def retreat(min_speed: float = 0.3) -> Retreat:
    """Return the retreat fallback."""
    return Retreat(min_speed=min_speed)


def sampled_search(to_boundary: bool = False) -> SampledSearch:
    """Return the sampled-search fallback (``to_boundary``: scaled commands reach the boundary)."""
    return SampledSearch(to_boundary=to_boundary)


def barrier_projection(alpha: float = 0.5, iterations: int = 3) -> BarrierProjection:
    """Return the barrier-projection fallback: slack budget ``alpha`` in (0, 1], up to ``iterations`` linearisations."""
    return BarrierProjection(alpha=alpha, iterations=iterations)
