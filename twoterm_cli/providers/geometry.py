"""The MuJoCo geometry provider: the filter's geometry-query protocol answered from a MuJoCo model.

:class:`MujocoGeometry` answers with ``mujoco.mj_geomDistance`` between the
payload's collision geoms, displaced by each offset with orientation held
fixed, and the region geoms. The displaced poses are written into a scratch
``MjData`` (synchronised from the live one once per control step), so the
live simulation is never disturbed. It imports MuJoCo only, not robosuite.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

from . import mjc
from ..filter.geometry import CONTACT, TERMINALS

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


# A filtered step asks for hundreds of geom distances; through the Python
# bindings each costs about 1.4 us of call overhead against about 0.5 us of
# MuJoCo's own work, and the Python loops around them cost more again. The
# same C function called from compiled loops (twoterm_cli/providers/mjc.py) gives the
# same numbers, about ten times faster.
if mjc.AVAILABLE:
    _mj_geom_distance = mjc.geom_distance

    @numba.njit(cache=True)
    def _geom_distance_c(m: int, d: int, g1: int, g2: int, distmax: float) -> float:
        # _geom_distance, statement for statement (same calls, same arithmetic, same order).
        r = _mj_geom_distance(m, d, g1, g2, distmax, 0)
        if r > 0.0:
            return r
        if _mj_geom_distance(m, d, g1, g2, _VERIFY_M, 0) < _VERIFY_M:
            return r
        lo, hi = _VERIFY_M, distmax
        for _ in range(16):
            mid = 0.5 * (lo + hi)
            v = _mj_geom_distance(m, d, g1, g2, mid, 0)
            if v >= mid:
                lo = mid
            elif v > 0.0:
                return v
            else:
                hi = mid
        return 0.5 * (lo + hi)

    @numba.njit(cache=True)
    def _min_distances_c(m: int, d: int, payload: np.ndarray, targets: np.ndarray, distmax: float, out: np.ndarray) -> None:
        # MujocoGeometry._distance for each target into ``out``.
        for i in range(targets.shape[0]):
            best = _geom_distance_c(m, d, payload[0], targets[i], distmax)
            for p in range(1, payload.shape[0]):
                v = _geom_distance_c(m, d, payload[p], targets[i], distmax)
                if v < best:  # min() keeps the first of equals
                    best = v
            out[i] = best

    @numba.njit(cache=True)
    def _query_c(m: int, d: int, geom_xpos: np.ndarray, payload: np.ndarray, base_xpos: np.ndarray,
                 offsets: np.ndarray, targets: np.ndarray, distmax: float, out: np.ndarray) -> None:
        # MujocoGeometry._query_py in compiled loops: ``geom_xpos`` is the scratch
        # MjData's own array, so the C calls see each displaced pose as written.
        P = payload.shape[0]
        for k in range(offsets.shape[0]):
            for p in range(P):
                for j in range(3):
                    geom_xpos[payload[p], j] = base_xpos[p, j] + offsets[k, j]
            _min_distances_c(m, d, payload, targets, distmax, out[k])
        for p in range(P):
            for j in range(3):
                geom_xpos[payload[p], j] = base_xpos[p, j]
else:  # pragma: no cover - a platform without the shared library next to the bindings
    _query_c = _min_distances_c = None


class MujocoGeometry:
    """Clearances of a payload to terminals and regions in a MuJoCo model (the geometry-query protocol).

    ``terminals`` (M, 2) are geom ids; ``regions`` maps each region kind to
    its (M,) geom ids, one per module, as the builders declare them;
    ``point_radius`` maps a kind whose geoms are thicker than its region (a
    point drawn as a small sphere) to that extra radius, a number or one per
    module (``builders.region_references`` derives it from the region
    declarations), which is added back to every distance to them;
    ``obstacles`` are the geoms whose touch counts as contact (everything but
    the gripper and the payload itself). Signed distances, metres; a deep
    overlap can read 0.0 instead of a negative depth, so callers treat
    ``<= 0`` as touching or penetrating.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, payload_geoms, terminals, regions: dict, obstacles,
                 distmax: float = DISTMAX_M, point_radius: dict | None = None, compiled: bool = True):
        self.model = model
        #: Whether queries run in compiled loops (same numbers, several times faster); False: the Python loops.
        self.compiled = bool(compiled) and _query_c is not None
        self.data = data
        self.payload = np.asarray(payload_geoms, dtype=int)
        self.terminals = np.asarray(terminals, dtype=int).reshape(-1, 2)
        self.regions = {k: np.asarray(v, dtype=int) for k, v in regions.items()}
        self.obstacles = np.asarray(obstacles, dtype=int)
        self.distmax = float(distmax)
        self.point_radius = dict(point_radius or {})
        self.scratch = mujoco.MjData(model)
        self._base_xpos = np.zeros((len(self.payload), 3))
        # Every geom a query measures to: their poses are copied into the scratch data each step.
        self._others = np.unique(np.concatenate([self.terminals.ravel(), *self.regions.values(), self.obstacles]))
        self._payload_mask = np.zeros(model.ngeom, dtype=bool)
        self._payload_mask[self.payload] = True
        self._obstacle_mask = np.zeros(model.ngeom, dtype=bool)
        self._obstacle_mask[self.obstacles] = True
        self.sync()

    @property
    def n_modules(self) -> int:
        return int(self.terminals.shape[0])

    def sync(self) -> None:
        """Copy the current poses of the payload and every queried geom from the live data into the scratch."""
        live, s = self.data, self.scratch
        for ids in (self.payload, self._others):
            s.geom_xpos[ids] = live.geom_xpos[ids]
            s.geom_xmat[ids] = live.geom_xmat[ids]
        self._base_xpos[:] = live.geom_xpos[self.payload]

    def _distance(self, data: mujoco.MjData, target: int) -> float:
        m, dm = self.model, self.distmax
        return min(_geom_distance(m, data, int(p), target, dm) for p in self.payload)

    def _query(self, offsets: np.ndarray, targets: np.ndarray) -> np.ndarray:
        if not self.compiled:
            return self._query_py(offsets, targets)
        offsets = np.ascontiguousarray(offsets, dtype=float).reshape(-1, 3)
        out = np.empty((offsets.shape[0], targets.size))
        s = self.scratch
        _query_c(self.model._address, s._address, s.geom_xpos, self.payload, self._base_xpos, offsets,
                 np.ascontiguousarray(targets.ravel()), self.distmax, out)
        return out

    def _query_py(self, offsets: np.ndarray, targets: np.ndarray) -> np.ndarray:
        # The reference the compiled query is tested against, and the path where it is unavailable.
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
        """Return (K, M, 2) clearances of the displaced payload to every terminal."""
        return self._query(offsets, self.terminals).reshape(-1, self.n_modules, 2)

    def clearances(self, query: str, offsets: np.ndarray) -> np.ndarray:
        if query == TERMINALS:
            return self.terminal_clearances(offsets)
        if query == CONTACT:
            return self._query(offsets, self.obstacles).min(axis=1) <= 0.0
        if query not in self.regions:
            raise ValueError(f"this workcell has no region {query!r}; it has {', '.join(sorted(self.regions)) or 'none'}")
        return self._query(offsets, self.regions[query]) + self.point_radius.get(query, 0.0)

    # -- true geometry of the live state (hazard scoring) ------------------------------------
    def true_terminal_clearances(self) -> np.ndarray:
        """Return (M, 2) signed clearances of the live payload to every terminal (metres)."""
        d = self.data
        if self.compiled:
            out = np.empty(self.terminals.size)
            _min_distances_c(self.model._address, d._address, self.payload, self.terminals.ravel(), self.distmax, out)
            return out.reshape(self.terminals.shape)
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
