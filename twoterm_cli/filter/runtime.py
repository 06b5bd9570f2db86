"""The runtime filter: one decision per control step between a policy and the robot."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import _validate
from .fallbacks import Fallback, FallbackRecord
from .forecast import gain_table
from .geometry import Geometry
from .predicates import Predicate

# The clip ufunc itself: np.clip's Python wrapper costs more than the clipping.
_clip = np.core.umath.clip


@dataclass(frozen=True)
class Decision:
    """What the filter decided at one control step."""

    rejected: bool  # the predicate rejected the policy's command
    slack: float  # slack of the policy's command
    fallback: str | None  # fallback that ran, None when the command was admitted
    record: FallbackRecord | None
    queries: int  # geometry entries (distance or contact queries) requested this step


class _Oracle:
    """Forecast slack of candidate translations against one geometry, counting queries."""

    __slots__ = ("predicate", "geometry", "horizon", "gain", "limit", "queries", "_query", "_k", "_pos", "_neg")

    def __init__(self, predicate: Predicate, geometry: Geometry, horizon: int, gain: np.ndarray, limit: float):
        self.predicate = predicate
        self.geometry = geometry
        self.horizon = horizon
        self.gain = gain
        self.limit = limit
        self.queries = 0
        self._query = predicate.query
        self._k = np.arange(1, horizon + 1, dtype=float)
        self._pos, self._neg = gain[0], gain[1]

    def clip(self, translations: np.ndarray) -> np.ndarray:
        return _clip(translations, -self.limit, self.limit)

    def _values(self, offsets: np.ndarray) -> np.ndarray:
        values = np.asarray(self.geometry.clearances(self._query, offsets))
        self.queries += values.size
        return values

    def _slacks(self, values: np.ndarray, c: int, h: int) -> np.ndarray:
        s = self.predicate.slacks(values.reshape((c, h) + values.shape[1:]))
        # min/max propagate NaN, so one check on the slacks covers every clearance.
        if not (s == s).all():
            raise ValueError(f"geometry returned NaN for query {self.predicate.query!r}")
        return s

    def __call__(self, translations: np.ndarray) -> np.ndarray:
        return self.slacks_of(self.forecast(translations))

    @property
    def forecast_key(self) -> tuple:
        """What :meth:`forecast` depends on besides the translations: oracles with equal keys forecast alike."""
        return (id(self.geometry), self._query, self.horizon, self.gain.tobytes(), self.limit)

    def forecast(self, translations: np.ndarray) -> np.ndarray:
        """Return the geometry's values (C * H, ...) for the forecast of each of ``translations`` (C, 3)."""
        u = self.clip(translations)
        c = u.shape[0]
        # Same arithmetic as forecast.displacements, inlined: this is the per-step hot path.
        step = np.where(u > 0.0, self._pos, self._neg) * u
        offsets = (self._k[None, :, None] * step[:, None, :]).reshape(c * self.horizon, 3)
        return self._values(offsets)

    def slacks_of(self, values: np.ndarray) -> np.ndarray:
        """Return the (C,) slacks of values from :meth:`forecast` (of this oracle or one with the same key)."""
        return self._slacks(values, values.shape[0] // self.horizon, self.horizon)

    def current(self) -> float:
        return float(self._slacks(self._values(np.zeros((1, 3))), 1, 1)[0])


class RuntimeFilter:
    """Evaluate the predicate on the forecast of each command; run the fallback when it rejects.

    ``gain`` converts a unit of commanded translation into metres of payload
    travel per control step for the forecast: one number, or a (2, 3) table
    per axis for positive and negative commands (:func:`forecast.gain_table`);
    ``action_limit`` bounds every translation component a fallback may
    command (the controller's input range). A rejected step whose executed
    translation is under ``HELD_FRACTION`` of a nonzero command is recorded
    as held, whichever fallback produced it: an almost-zero step is a hold.
    The filter holds no per-episode state: it can be shared, copied or snapshot freely.
    """

    HELD_FRACTION = 0.05

    def __init__(
        self,
        predicate: Predicate,
        fallback: Fallback,
        horizon: int = 3,
        gain=0.05,
        action_limit: float = 1.0,
    ):
        if not isinstance(predicate, Predicate):
            raise ValueError(f"predicate must be a Predicate, got {predicate!r}")
        if not callable(fallback):
            raise ValueError(f"fallback must be callable, got {fallback!r}")
        self.predicate = predicate
        self.fallback = fallback
        self.horizon = _validate.positive_int("horizon", horizon)
        self.gain = gain_table(gain)
        if not np.isfinite(action_limit) or action_limit <= 0:
            raise ValueError(f"action_limit must be finite and > 0, got {action_limit!r}")
        self.action_limit = float(action_limit)

    def oracle(self, geometry: Geometry) -> _Oracle:
        """Return a slack oracle over ``geometry`` with this filter's forecast settings."""
        return _Oracle(self.predicate, geometry, self.horizon, self.gain, self.action_limit)

    def slack(self, action: np.ndarray, geometry: Geometry) -> float:
        """Return the forecast slack of the policy's ``action`` (what :meth:`step` decides on)."""
        a = _validate.action(action)
        return float(self.oracle(geometry)(a[None, :3])[0])

    def step(self, action: np.ndarray, geometry: Geometry, slack: float | None = None) -> tuple[np.ndarray, Decision]:
        """Return the executed action and the decision for the policy's ``action`` at this step.

        ``slack``: the forecast slack of ``action`` when the caller already
        has it from this filter's forecast on ``geometry`` (prefix sharing
        computes one forecast for several arms); it is not counted in
        ``Decision.queries`` then.
        """
        a = _validate.action(action)
        oracle = None  # made only when needed: a given slack that admits needs none
        if slack is None:
            oracle = self.oracle(geometry)
            slack = float(oracle(a[None, :3])[0])
        if slack > 0.0:
            return a.copy(), Decision(False, slack, None, None, 0 if oracle is None else oracle.queries)
        if oracle is None:
            oracle = self.oracle(geometry)
        executed, record = self.fallback(a, oracle, slack)
        if not record.held:
            u, x = a[:3], executed[:3]
            uu = float(u @ u)
            if uu > 0.0 and float(x @ x) < (self.HELD_FRACTION ** 2) * uu:
                record = replace(record, held=True)
        return executed, Decision(True, slack, record.fallback, record, oracle.queries)

    def params(self) -> dict:
        """Return the filter's configuration as plain data."""
        fb = self.fallback.params() if hasattr(self.fallback, "params") else {"name": repr(self.fallback)}
        return {
            "predicate": self.predicate.params(),
            "fallback": fb,
            "horizon": self.horizon,
            "gain": self.gain.tolist(),
            "action_limit": self.action_limit,
        }
