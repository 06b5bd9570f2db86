"""Sensing error: a standing bias in the clearances the filter sees, drawn once per episode.

Pure numpy (no simulator), so a perception pipeline can wrap its own
geometry the same way. Hazard is always scored on true geometry; only the
filter sees the bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..filter.geometry import CONTACT, TERMINALS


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

    Terminal clearances get the (M, 2) bias; region clearances of any kind
    get the common (payload) part, the mean bias; contact is passed through.
    """

    def __init__(self, inner, bias: np.ndarray):
        self.inner = inner
        self.bias = np.asarray(bias, dtype=float)
        self._common = float(self.bias.mean()) if self.bias.size else 0.0

    @property
    def n_modules(self) -> int:
        return self.inner.n_modules

    def terminal_clearances(self, offsets: np.ndarray) -> np.ndarray:
        # Through the protocol's one method, so any Geometry can be wrapped (not only twoterm's providers).
        return np.asarray(self.inner.clearances(TERMINALS, offsets)) + self.bias[None]

    def clearances(self, query: str, offsets: np.ndarray) -> np.ndarray:
        if query == TERMINALS:
            return self.terminal_clearances(offsets)
        values = self.inner.clearances(query, offsets)
        return values if query == CONTACT else values + self._common
