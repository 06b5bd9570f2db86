"""The episode record a worker hands to the writer: a summary and columnar per-step arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EpisodeRecord:
    """Everything stored for one (arm, seed). Arrays have T rows (one per control step).

    Shapes: payload_pos (T, 3) m; true_clearance and seen_clearance (T, M, 2) m;
    rejected, contact (T,) bool; slack (T,) m (NaN when no filter ran);
    fallback (T,) object, str or None; cmd and exec (T, 3) commanded and
    executed translation (action units); held, no_direction (T,) bool or
    None when no filter ran; activations: offline occupancy counts.
    """

    seed: int
    status: str  # ok | error
    success: bool | None
    payload_pos: np.ndarray
    true_clearance: np.ndarray
    seen_clearance: np.ndarray
    rejected: np.ndarray
    fallback: np.ndarray
    slack: np.ndarray
    contact: np.ndarray
    cmd: np.ndarray
    exec: np.ndarray
    error: str | None = None
    wall_s: float | None = None
    held: np.ndarray | None = None  # (T,) bool: the fallback found nothing admissible and held
    no_direction: np.ndarray | None = None  # (T,) bool: barrier projection found no correction
    activations: dict = field(default_factory=dict)  # {(predicate, margin_m): steps it would have rejected}
    forecast_err_median_m: float | None = None  # one-step forecast error while the payload was carried
    forecast_err_p90_m: float | None = None
    inherited_steps: int = 0  # leading steps taken from a shared trunk rather than simulated

    @property
    def steps(self) -> int:
        return int(self.payload_pos.shape[0])

    @property
    def n_modules(self) -> int:
        return int(self.true_clearance.shape[1]) if self.true_clearance.ndim == 3 else 0

    @property
    def interventions(self) -> int:
        return int(np.count_nonzero(self.rejected))

    @property
    def contact_steps(self) -> int:
        return int(np.count_nonzero(self.contact))

    @property
    def tightest_clearance_m(self) -> float | None:
        """Min over steps and module pairs of the pair's larger true clearance (m), None if no steps."""
        if self.steps == 0 or self.n_modules == 0:
            return None
        return float(self.true_clearance.max(axis=2).min())

    @property
    def tightest_contact_m(self) -> float | None:
        """Min over the steps in contact of the pairs' larger true clearance (m); None if never in contact."""
        if self.steps == 0 or self.n_modules == 0 or not self.contact.any():
            return None
        return float(self.true_clearance[self.contact].max(axis=2).min())

    def hazard(self, allowance_m: float) -> bool:
        """Return whether some pair's larger clearance was <= ``allowance_m`` at some step."""
        t = self.tightest_clearance_m
        return t is not None and t <= allowance_m

    @classmethod
    def failed(cls, seed: int, error: str, n_modules: int, wall_s: float | None = None) -> "EpisodeRecord":
        """Return an error record with no steps."""
        z3 = np.zeros((0, 3))
        zc = np.zeros((0, n_modules, 2))
        zb = np.zeros(0, dtype=bool)
        return cls(seed, "error", None, z3, zc, zc.copy(), zb, np.zeros(0, dtype=object), np.zeros(0), zb.copy(), z3.copy(), z3.copy(), error, wall_s)
