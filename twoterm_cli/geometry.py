"""Geometry providers: the filter's geometry-query protocol answered from MuJoCo, and sensing bias.

:class:`MujocoGeometry` answers with ``mujoco.mj_geomDistance`` between the
payload's collision geoms, displaced by each offset with orientation held
fixed, and the region geoms. The displaced poses are written into a scratch
``MjData`` (synchronised from the live one once per control step), so the
live simulation is never disturbed. It imports MuJoCo only, not robosuite.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

#: Distance queries are clamped here (MuJoCo returns distmax beyond it). It is
#: the paper's 250 mm measurement window, far above every margin and allowance.
DISTMAX_M = 0.25


_VERIFY_M = 1e-5  # below this, a 0 from mj_geomDistance is taken as real contact


def _geom_distance(m: mujoco.MjModel, d: mujoco.MjData, g1: int, g2: int, distmax: float) -> float:
    """Return the signed distance between two geoms, clamped at ``distmax`` (metres).

    MuJoCo's box-box collider can return 0.0 for boxes that are apart but
    within distmax (seen with tilted boxes in MuJoCo 3.9; its "within
    distmax" answer is right, the value is not). A result <= 0 is therefore
    checked against a tiny distmax; if the geoms are in fact apart, the
    distance is found by bisection on distmax, where each answer is only
    "farther than" or "within". Real contact costs one extra call.
    """
    r = mujoco.mj_geomDistance(m, d, g1, g2, distmax, None)
    if r > 0.0:
        return r
    if mujoco.mj_geomDistance(m, d, g1, g2, _VERIFY_M, None) < _VERIFY_M:
        return r  # touching or penetrating
    lo, hi = _VERIFY_M, distmax
    for _ in range(16):
        mid = 0.5 * (lo + hi)
        v = mujoco.mj_geomDistance(m, d, g1, g2, mid, None)
        if v >= mid:
            lo = mid
        elif v > 0.0:
            return v
        else:
            hi = mid
    return 0.5 * (lo + hi)


class MujocoGeometry:
    """Clearances of a payload to terminals and regions in a MuJoCo model.

    ``terminals`` (M, 2), ``midpoints`` (M,), ``gaps`` (M,) are geom ids;
    ``obstacles`` are the geoms whose touch counts as contact (everything
    but the gripper and the payload itself). Signed distances, metres; a
    deep overlap can read 0.0 instead of a negative depth, so callers treat
    ``<= 0`` as touching or penetrating. The midpoint geoms are small
    spheres standing for points: ``point_radius`` is added back to every
    distance to them.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, payload_geoms, terminals, midpoints, gaps, obstacles,
                 distmax: float = DISTMAX_M, point_radius: float = 0.0):
        self.model = model
        self.data = data
        self.payload = np.asarray(payload_geoms, dtype=int)
        self.terminals = np.asarray(terminals, dtype=int).reshape(-1, 2)
        self.midpoints = np.asarray(midpoints, dtype=int)
        self.gaps = np.asarray(gaps, dtype=int)
        self.obstacles = np.asarray(obstacles, dtype=int)
        self.distmax = float(distmax)
        self.point_radius = float(point_radius)
        self.scratch = mujoco.MjData(model)
        self._base_xpos = np.zeros((len(self.payload), 3))
        self._others = np.unique(np.concatenate([self.terminals.ravel(), self.midpoints, self.gaps, self.obstacles]))
        self._payload_mask = np.zeros(model.ngeom, dtype=bool)
        self._payload_mask[self.payload] = True
        self._obstacle_mask = np.zeros(model.ngeom, dtype=bool)
        self._obstacle_mask[self.obstacles] = True
        self.sync()

    @property
    def n_modules(self) -> int:
        return int(self.terminals.shape[0])

    def sync(self) -> None:
        """Copy the current poses of the payload and region geoms from the live data into the scratch."""
        live, s = self.data, self.scratch
        for ids in (self.payload, self._others):
            s.geom_xpos[ids] = live.geom_xpos[ids]
            s.geom_xmat[ids] = live.geom_xmat[ids]
        self._base_xpos[:] = live.geom_xpos[self.payload]

    def _distance(self, data: mujoco.MjData, target: int) -> float:
        m, dm = self.model, self.distmax
        return min(_geom_distance(m, data, int(p), target, dm) for p in self.payload)

    def _query(self, offsets: np.ndarray, targets: np.ndarray) -> np.ndarray:
        offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)
        out = np.empty((offsets.shape[0], targets.size))
        s, flat = self.scratch, targets.ravel().tolist()
        for k, o in enumerate(offsets):
            s.geom_xpos[self.payload] = self._base_xpos + o
            for i, g in enumerate(flat):
                out[k, i] = self._distance(s, g)
        s.geom_xpos[self.payload] = self._base_xpos
        return out

    def terminal_clearances(self, offsets: np.ndarray) -> np.ndarray:
        return self._query(offsets, self.terminals).reshape(-1, self.n_modules, 2)

    def midpoint_clearances(self, offsets: np.ndarray) -> np.ndarray:
        return self._query(offsets, self.midpoints) + self.point_radius

    def gap_clearances(self, offsets: np.ndarray) -> np.ndarray:
        return self._query(offsets, self.gaps)

    def contact(self, offsets: np.ndarray) -> np.ndarray:
        return self._query(offsets, self.obstacles).min(axis=1) <= 0.0

    # -- true geometry of the live state (hazard scoring) ------------------------------------
    def true_terminal_clearances(self) -> np.ndarray:
        """Return (M, 2) signed clearances of the live payload to every terminal (metres)."""
        d = self.data
        return np.array([[self._distance(d, int(g)) for g in pair] for pair in self.terminals])

    def in_contact(self) -> bool:
        """Return whether the live payload touches any obstacle (from MuJoCo's contact list)."""
        d = self.data
        n = d.ncon
        if n == 0:
            return False
        g = d.contact.geom[:n]  # (n, 2) geom pairs
        a, b = g[:, 0], g[:, 1]
        pm, om = self._payload_mask, self._obstacle_mask
        return bool(((pm[a] & om[b]) | (pm[b] & om[a])).any())


@dataclass(frozen=True)
class SensingNoise:
    """A standing error in the clearances the filter sees, drawn once per episode.

    kind 'terminal': independent N(0, sigma^2) biases per terminal; 'payload':
    one common bias on every clearance (an underestimated payload makes every
    clearance look larger); 'none': exact geometry.
    """

    kind: str = "none"
    sigma_m: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("none", "terminal", "payload"):
            raise ValueError(f"noise kind must be none, terminal or payload, got {self.kind!r}")
        if not np.isfinite(self.sigma_m) or self.sigma_m < 0:
            raise ValueError(f"noise sigma must be finite and >= 0 (metres), got {self.sigma_m!r}")

    def draw(self, rng: np.random.Generator, n_modules: int) -> np.ndarray:
        """Return the (M, 2) bias for one episode (metres)."""
        if self.kind == "none" or self.sigma_m == 0.0:
            return np.zeros((n_modules, 2))
        if self.kind == "terminal":
            return rng.normal(0.0, self.sigma_m, size=(n_modules, 2))
        return np.full((n_modules, 2), rng.normal(0.0, self.sigma_m))


class BiasedGeometry:
    """Wrap a geometry, adding a fixed bias to the clearances the filter sees.

    Terminal clearances get the (M, 2) bias; region clearances get the
    common (payload) part, the mean bias; contact is passed through.
    """

    def __init__(self, inner, bias: np.ndarray):
        self.inner = inner
        self.bias = np.asarray(bias, dtype=float)
        self._common = float(self.bias.mean()) if self.bias.size else 0.0

    @property
    def n_modules(self) -> int:
        return self.inner.n_modules

    def terminal_clearances(self, offsets: np.ndarray) -> np.ndarray:
        return self.inner.terminal_clearances(offsets) + self.bias[None]

    def midpoint_clearances(self, offsets: np.ndarray) -> np.ndarray:
        return self.inner.midpoint_clearances(offsets) + self._common

    def gap_clearances(self, offsets: np.ndarray) -> np.ndarray:
        return self.inner.gap_clearances(offsets) + self._common

    def contact(self, offsets: np.ndarray) -> np.ndarray:
        return self.inner.contact(offsets)
