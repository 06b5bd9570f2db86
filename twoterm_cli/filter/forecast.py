"""Forecast of payload displacements from a commanded translation, orientation held fixed."""

from __future__ import annotations

import numpy as np

from . import _validate


def gain_table(gain) -> np.ndarray:
    """Return the forecast gain as a (2, 3) array: row 0 for positive, row 1 for negative command components.

    ``gain`` is metres of payload travel per control step per unit of
    commanded translation: one number for every axis and sign, or a (2, 3)
    array (travel differs by direction under an operational-space controller;
    see :mod:`twoterm_cli.control`).
    """
    g = np.asarray(gain, dtype=float)
    if g.ndim == 0:
        g = np.full((2, 3), float(g))
    if g.shape != (2, 3) or not np.isfinite(g).all() or (g <= 0).any():
        raise ValueError(f"gain must be a finite number > 0 or a (2, 3) array of them "
                         f"(metres per unit action per step; rows: positive, negative commands), got {gain!r}")
    return g


def step_displacement(translations: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Return the one-step payload displacement (C, 3) in metres for translations (C, 3) under a gain table."""
    u = np.asarray(translations, dtype=float)
    return np.where(u > 0.0, table[0], table[1]) * u


def displacements(translations: np.ndarray, horizon: int, gain) -> np.ndarray:
    """Return payload displacements (C, H, 3) in metres for commanded translations (C, 3).

    Step k (1..H) is displaced by ``k`` one-step displacements: the command is
    assumed to be held over the horizon, and orientation does not change, so
    every predicate sees the same forecast geometry.
    """
    horizon = _validate.positive_int("horizon", horizon)
    table = gain_table(gain)
    u = np.asarray(translations, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3:
        raise ValueError(f"translations must have shape (C, 3), got {u.shape}")
    k = np.arange(1, horizon + 1, dtype=float)
    return k[None, :, None] * step_displacement(u, table)[:, None, :]
