"""Boundary checks shared by the filter core; each raises ValueError naming the bad value."""

from __future__ import annotations

import math

import numpy as np


def margin(name: str, value: float) -> float:
    """Return ``value`` as a float margin in metres, or raise if negative or non-finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in metres, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"{name} must be finite and >= 0 (metres), got {value!r}")
    return v


def positive_int(name: str, value: int) -> int:
    """Return ``value`` as an int >= 1, or raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def clearances(values: np.ndarray, ndim: int, what: str, last: int | None = None) -> np.ndarray:
    """Return ``values`` as a float array of ``ndim`` dims (optionally last axis ``last``), finite."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim != ndim or (last is not None and arr.shape[-1] != last) or 0 in arr.shape:
        want = f"{ndim}-D" + (f" with last axis {last}" if last is not None else "")
        raise ValueError(f"{what} must be a non-empty {want} array, got shape {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError(f"{what} contains NaN at index {tuple(np.argwhere(np.isnan(arr))[0])}")
    return arr


def translation(u: np.ndarray, what: str = "translation") -> np.ndarray:
    """Return ``u`` as a finite float array of shape (3,)."""
    arr = np.asarray(u, dtype=float)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{what} must be a finite array of shape (3,), got {u!r}")
    return arr


def action(a: np.ndarray) -> np.ndarray:
    """Return ``a`` as a finite 1-D float array with at least 3 entries (translation first)."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 1 or arr.shape[0] < 3 or not np.isfinite(arr).all():
        raise ValueError(f"action must be a finite 1-D array whose first 3 entries are the translation, got {a!r}")
    return arr
