"""Synthetic episode records for store and report tests (no simulator)."""

import numpy as np

from twoterm_cli.store import EpisodeRecord


def synthetic_record(seed: int, steps: int = 50, modules: int = 1, tightest: float | None = None, success: bool = True,
                     interventions: int = 0) -> EpisodeRecord:
    """Return a deterministic record; with ``tightest`` the smallest pair-max clearance is exactly that."""
    rng = np.random.default_rng(seed)
    true = rng.uniform(0.06, 0.3, size=(steps, modules, 2))
    if tightest is not None:
        true[steps // 2, 0, :] = [tightest, tightest - 0.001]
    rejected = np.zeros(steps, dtype=bool)
    rejected[:interventions] = True
    fallback = np.array([("retreat" if r else None) for r in rejected], dtype=object)
    return EpisodeRecord(
        seed=seed, status="ok", success=success,
        payload_pos=rng.normal(size=(steps, 3)), true_clearance=true, seen_clearance=true + 0.001,
        rejected=rejected, fallback=fallback, slack=np.where(rejected, -0.001, 0.01), contact=np.zeros(steps, dtype=bool),
        cmd=rng.uniform(-1, 1, (steps, 3)), exec=rng.uniform(-1, 1, (steps, 3)), wall_s=0.1,
    )
