"""Fallbacks: what the filter executes when the predicate rejects the policy's translation.

Every fallback receives the commanded action and an :class:`Oracle` that
returns the forecast slack of candidate translations, and returns the
executed action plus a :class:`FallbackRecord`. Only the translation (the
first three entries) is changed; rotation and gripper pass through.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar, Protocol

import numpy as np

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


def _with_translation(action: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = action.copy()
    out[:3] = u
    return out


def _probes(at: np.ndarray, eps: float) -> np.ndarray:
    return at[None, :] + eps * _AXES


def _unit_gradient(s: np.ndarray, eps: float) -> tuple[np.ndarray, float]:
    # Central differences from slacks at the six _AXES probes.
    g = (s[:3] - s[3:]) / (2.0 * eps)
    n = float(np.sqrt(g @ g))
    return (g / n if n > 1e-9 else np.zeros(3)), n


def escape_direction(oracle: Oracle, at: np.ndarray, eps: float = 0.05) -> np.ndarray:
    """Return the unit direction of steepest slack increase at translation ``at`` (zeros if flat).

    Central differences over the six axis directions in one batched query;
    the slack is a min/max of clearances, so this is a subgradient estimate.
    """
    return _unit_gradient(oracle(_probes(at, eps)), eps)[0]


def retreat_points(u: np.ndarray, oracle: Oracle, min_speed: float, escape: np.ndarray | None = None) -> np.ndarray:
    """Return (C, 3) retreat candidates: escape direction, then the 26 grid directions, at retreat speed."""
    speed = max(float(np.sqrt(u @ u)), min_speed)
    e = escape_direction(oracle, np.zeros(3)) if escape is None else escape
    dirs = _DIRECTIONS if not e.any() else np.concatenate([e[None, :], _DIRECTIONS])
    return oracle.clip(speed * dirs)


@dataclass(frozen=True)
class Hold:
    """Remove the commanded translation; rotation and gripper pass through."""

    name: ClassVar[str] = "hold"

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        return _hold(self.name, action, oracle, slack_u, 0)

    def params(self) -> dict:
        return {"name": self.name}


def _hold(name: str, action: np.ndarray, oracle: Oracle, slack_u: float, n: int, **kw) -> tuple[np.ndarray, FallbackRecord]:
    zero = np.zeros(3)
    after = float(oracle(zero[None])[0])
    return _with_translation(action, zero), FallbackRecord(name, slack_u, after, held=True, candidates=n + 1, **kw)


@dataclass(frozen=True)
class Retreat:
    """Among candidate directions, execute the admissible one with the largest slack.

    Candidates are the escape direction (steepest slack increase from the
    current pose) followed by 26 fixed grid directions, each at speed
    ``max(|u|, min_speed)`` so the payload actually moves away from the
    active constraint. Ties go to the earlier candidate. Holds if none is admissible.
    """

    min_speed: float = 0.3
    name: ClassVar[str] = "retreat"

    def __post_init__(self) -> None:
        if not np.isfinite(self.min_speed) or self.min_speed <= 0:
            raise ValueError(f"min_speed must be finite and > 0, got {self.min_speed!r}")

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

    def params(self) -> dict:
        return {"name": self.name, "min_speed": self.min_speed}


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


@dataclass(frozen=True)
class SampledSearch:
    """Execute the first admissible candidate of a fixed list ordered by deviation from u.

    The list: scaled commands ``f * s * u`` for f = 1, 1/2, 1/4, where s is the
    scale that closes half the gap to the constraint boundary along u (or, with
    ``to_boundary``, reaches the boundary), the gap located by two rounds of
    a 16-point grid over scales of u (the largest scale before the first rejection); then blends
    ``(1 - b) u + b |u| e`` for b = 1/4, 1/2, 3/4 with the escape direction e;
    then ``|u| e`` itself. Holds if none is admissible.
    """

    to_boundary: bool = False
    name: ClassVar[str] = "sampled_search"
    _BLENDS: ClassVar[tuple[float, ...]] = (0.25, 0.5, 0.75, 1.0)
    _SCALES: ClassVar[tuple[float, ...]] = (1.0, 0.5, 0.25)
    _GAP_GRID: ClassVar[np.ndarray] = np.linspace(0.0, 1.0, 17)[1:]
    _EPS: ClassVar[float] = 0.05

    def candidates(self, u: np.ndarray, oracle: Oracle, slack_u: float) -> np.ndarray:
        """Return the ordered (C, 3) candidate list for command ``u`` with slack ``slack_u``."""
        # The gap: how far along u the forecast stays admissible. The first grid
        # round shares one batched query with the escape-direction probes.
        grid = self._GAP_GRID
        first = oracle(np.concatenate([grid[:, None] * u[None, :], self._EPS * _AXES]))
        e = _unit_gradient(first[len(grid):], self._EPS)[0]
        s_b = _boundary_scale(oracle, u, grid, first[: len(grid)] > 0.0)
        s = s_b if self.to_boundary else 0.5 * s_b
        scaled = np.array([f * s for f in self._SCALES])[:, None] * u[None, :]
        speed = float(np.sqrt(u @ u))
        if speed == 0.0 or not e.any():
            return oracle.clip(scaled)
        b = np.array(self._BLENDS)[:, None]
        blends = (1.0 - b) * u[None, :] + b * speed * e[None, :]
        return oracle.clip(np.concatenate([scaled, blends]))

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        u = action[:3]
        cands = self.candidates(u, oracle, slack_u)
        s = oracle(cands)
        ok = np.flatnonzero(s > 0.0)
        if ok.size:
            i = int(ok[0])
            rec = FallbackRecord(self.name, slack_u, float(s[i]), held=False, candidates=len(cands))
            return _with_translation(action, cands[i]), rec
        return _hold(self.name, action, oracle, slack_u, len(cands))

    def params(self) -> dict:
        return {"name": self.name, "to_boundary": self.to_boundary}


@dataclass(frozen=True)
class BarrierProjection:
    """Approximate ``min |u' - u|^2 s.t. h(u') >= (1 - alpha) h0`` by linearisation and bisection.

    h is linearised at u (central differences over the six axis probes) and
    u is projected along the gradient onto the linearised constraint. Because
    h is a min/max of clearances, that line is searched together with the 26
    fixed grid directions, on lengths up to ``reach`` units of action, and
    with the retreat points (feasible points of the same problem); the
    closest correction that is admissible and meets the required slack is then
    bisected back toward u along its direction (batched bisection). If no
    correction meets the required slack, it holds and reports ``no_direction``.
    """

    alpha: float = 0.5
    eps: float = 0.05
    reach: float = 2.0
    min_speed: float = 0.3  # speed of the retreat points in the candidate pool
    bisections: int = 1  # rounds of batched bisection, each over _GRID_POINTS points
    name: ClassVar[str] = "barrier_projection"
    _GRID_POINTS: ClassVar[int] = 16
    # Correction lengths (fractions of reach) tried along each direction; bisection refines.
    _LENGTHS: ClassVar[np.ndarray] = np.array([0.05, 0.15, 0.4, 1.0])


    def __post_init__(self) -> None:
        if not (np.isfinite(self.alpha) and 0.0 < self.alpha <= 1.0):
            raise ValueError(f"alpha must lie in (0, 1], got {self.alpha!r}")

    def __call__(self, action: np.ndarray, oracle: Oracle, slack_u: float) -> tuple[np.ndarray, FallbackRecord]:
        u = action[:3]
        # One query: the zero command (its forecast is the current pose, so its
        # slack is h0), gradient probes at u, escape probes at the current pose.
        steps = self.eps * _AXES
        probes = oracle(np.concatenate([_ZERO, u + steps, steps]))
        h0 = float(probes[0])
        required = (1.0 - self.alpha) * h0

        def meets(s: np.ndarray) -> np.ndarray:
            # The corrected action must also be admissible, even when h0 <= 0.
            return (s >= required) & (s > 0.0)

        g, gn = _unit_gradient(probes[1:7], self.eps)
        e = _unit_gradient(probes[7:], self.eps)[0]
        n = 13
        # Correction directions: the linearised constraint's gradient first, then
        # the fixed grid, because h is a min/max of clearances and one
        # linearisation can point along the wrong face of it.
        lengths = self.reach * self._LENGTHS
        pool = [u + self.reach * _GRID_OFFSETS]
        if gn >= 1e-9:
            t_lin = min(max((max(required, 0.0) - slack_u) / gn, 1e-3), self.reach)
            pool.append(u + np.append(lengths, t_lin)[:, None] * g)
        # The retreat points are feasible points of the same problem too; with
        # them in the pool the projection is never farther from u than retreat.
        pool.append(retreat_points(u, oracle, self.min_speed, escape=e))
        pts = oracle.clip(np.concatenate(pool))
        s = oracle(pts)
        n += len(pts)
        ok = meets(s)
        if not ok.any():
            return _hold(self.name, action, oracle, slack_u, n, no_direction=True)
        diff = pts - u[None, :]
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        i = int(np.flatnonzero(ok)[np.argmin(dist[ok])])
        best, best_s, hi = pts[i], float(s[i]), float(dist[i])
        direction = diff[i] / max(hi, 1e-12)
        lo = 0.0
        for _ in range(self.bisections):
            t = lo + (hi - lo) * _BISECT
            cand_t = oracle.clip(u[None, :] + t[:, None] * direction[None, :])
            st = oracle(cand_t)
            n += len(cand_t)
            good = np.flatnonzero(meets(st))
            if good.size:
                k = int(good[0])
                hi, best, best_s = float(t[k]), cand_t[k], float(st[k])
                lo = float(t[k - 1]) if k > 0 else lo
            else:
                lo = float(t[-1])
        rec = FallbackRecord(self.name, slack_u, best_s, held=False, candidates=n)
        return _with_translation(action, best), rec

    def params(self) -> dict:
        return {"name": self.name, "alpha": self.alpha}


# Constant candidate offsets, built once: the per-step path avoids rebuilding them.
_ZERO = np.zeros((1, 3))
_GRID_OFFSETS = (BarrierProjection._LENGTHS[None, :, None] * _DIRECTIONS[:, None, :]).reshape(-1, 3)
_BISECT = np.arange(1, BarrierProjection._GRID_POINTS) / BarrierProjection._GRID_POINTS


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


def barrier_projection(alpha: float = 0.5) -> BarrierProjection:
    """Return the barrier-projection fallback with slack budget ``alpha`` in (0, 1]."""
    return BarrierProjection(alpha=alpha)
