"""Forecast of payload displacements from a commanded translation, orientation held fixed."""

from __future__ import annotations

import numpy as np

from . import _validate


def displacements(translations: np.ndarray, horizon: int, gain: float) -> np.ndarray:
    """Return payload displacements (C, H, 3) in metres for commanded translations (C, 3).

    Step k (1..H) is displaced by ``k * gain * u``: the command is assumed to be
    held over the horizon, and orientation does not change, so every
    predicate sees the same forecast geometry. ``gain`` is metres of payload
    travel per control step per unit of commanded translation.
    """
    horizon = _validate.positive_int("horizon", horizon)
    if not np.isfinite(gain) or gain <= 0:
        raise ValueError(f"gain must be finite and > 0 (metres per unit action per step), got {gain!r}")
    u = np.asarray(translations, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3:
        raise ValueError(f"translations must have shape (C, 3), got {u.shape}")
    k = np.arange(1, horizon + 1, dtype=float)
    return (gain * k)[None, :, None] * u[:, None, :]
