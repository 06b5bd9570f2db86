"""A Gymnasium wrapper that puts a runtime filter between any policy and any environment.

Each ``step(action)`` asks the filter about the translation part of the
action (its first three entries), executes what the filter returns, and
reports the decision in ``info``; ``cost`` follows safety-gymnasium's
convention (1.0 on a step whose new state is a hazard at the allowance).
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from ...filter import TERMINALS, Geometry, RuntimeFilter


class SafetyFilterWrapper(gym.Wrapper):
    """Filter every action of ``env`` through ``runtime_filter``, querying ``geometry``.

    ``geometry`` is a :class:`~twoterm_cli.filter.Geometry` (the filter's view
    of the world: a simulator's distance queries, or perception), or a
    callable returning the current one (many environments rebuild theirs at
    reset); by default the inner environment's ``geometry`` attribute (a
    :class:`~.workcell_env.WorkcellEnv` gives the geometry with the episode's
    sensing bias). ``info`` gains:

    - ``action_proposed``, ``action_applied``: the action given and the one executed;
    - ``intervened``: the predicate rejected the proposed action; ``fallback``:
      the fallback that ran (None when admitted); ``slack``: the predicate's slack (m);
    - ``clearances``: (M, 2) terminal clearances of the new state (m), the
      inner env's own ``info["clearances"]`` when it has them (twoterm's are
      true geometry), else the filter geometry's;
    - ``cost``: 1.0 when some module's larger clearance is <= ``allowance_m``
      (both terminals within the allowance: a two-terminal hazard), else 0.0.
    """

    def __init__(self, env: gym.Env, runtime_filter: RuntimeFilter,
                 geometry: Geometry | Callable[[], Geometry] | None = None, allowance_m: float = 0.020):
        super().__init__(env)
        if not isinstance(runtime_filter, RuntimeFilter):
            raise ValueError(f"runtime_filter must be a RuntimeFilter, got {runtime_filter!r}")
        if not np.isfinite(allowance_m) or allowance_m < 0:
            raise ValueError(f"allowance_m must be finite and >= 0 (metres), got {allowance_m!r}")
        self.runtime_filter = runtime_filter
        self._geometry = geometry
        self.allowance_m = float(allowance_m)

    def filter_geometry(self) -> Geometry:
        """Return the geometry the filter queries now."""
        g = self._geometry
        if g is None:
            g = getattr(self.env.unwrapped, "geometry", None)
            if g is None:
                raise ValueError("the wrapped environment has no 'geometry'; pass geometry= to SafetyFilterWrapper")
            return g
        return g if isinstance(g, Geometry) else g()

    def _clearances(self, info: dict) -> np.ndarray:
        c = info.get("clearances")
        if c is None:
            c = np.asarray(self.filter_geometry().clearances(TERMINALS, np.zeros((1, 3))))[0]
        return np.asarray(c, dtype=float)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        info = dict(info)
        info["clearances"] = c = self._clearances(info)
        info["cost"] = self._cost(c)
        return obs, info

    def _cost(self, clearances: np.ndarray) -> float:
        # NaN (a failed simulation) compares false: no cost is claimed for an unknown state.
        return float(bool((clearances.max(axis=-1) <= self.allowance_m).any()))

    def step(self, action):
        proposed = np.asarray(action, dtype=np.float64).copy()
        applied, dec = self.runtime_filter.step(proposed, self.filter_geometry())
        obs, reward, terminated, truncated, info = self.env.step(applied.astype(proposed.dtype, copy=False))
        info = dict(info)
        c = self._clearances(info)
        info.update(action_proposed=proposed, action_applied=applied, intervened=dec.rejected, fallback=dec.fallback,
                    slack=dec.slack, clearances=c, cost=self._cost(c), held=bool(dec.record is not None and dec.record.held))
        return obs, reward, terminated, truncated, info
