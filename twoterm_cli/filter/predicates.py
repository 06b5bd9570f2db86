"""Safety predicates: each maps forecast geometry to a slack h; the action is admissible iff h > 0.

Shapes: ``slack`` takes the values of one forecast, (H, ...); ``slacks`` a
batch of candidate forecasts, (C, H, ...), and returns (C,). For the terminal
predicates the trailing shape is (M, 2): modules x that module's two
terminals. Margins are metres. A clearance exactly at the margin is rejected,
because ``d <= rho`` is the unsafe set.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from . import _validate
from .geometry import CONTACT, TERMINALS
from .params import Declared, param
from .registry import register_predicate


def margin(**meta):
    """Declare the margin rho: metres, >= 0, carried by the arm's ``margin_m``."""
    return param(unit="metres", low=0.0, arm="margin_m", help="margin rho", **meta)


class Predicate(Declared, ABC):
    """A predicate: which geometry query it needs and the slack it computes from it.

    A predicate is ``@register_predicate(label, ...)`` on a subclass that is a
    ``@dataclass(frozen=True)`` with a ``name`` ClassVar (the stored name),
    a ``query`` ClassVar (the geometry query or region kind it measures),
    its parameters declared with :func:`~twoterm_cli.filter.params.param`
    (the margin with :func:`margin`: the arm's ``margin_m`` sets it; one
    declared ``arm="floor_m"`` takes the arm's floor) and ``slacks``.
    Validation, the command line's margin and floor options, and the stored
    identity come from the declaration.
    """

    name: ClassVar[str]
    query: ClassVar[str] = TERMINALS  # the geometry query it needs (a region kind for region keep-outs)
    _trailing: ClassVar[tuple[int | None, ...]] = (None, 2)

    @abstractmethod
    def slacks(self, values: np.ndarray) -> np.ndarray:
        """Return (C,) slacks for a batch of forecasts (C, H, ...); no validation."""

    def slack(self, values: np.ndarray) -> float:
        """Return the slack (metres, or +-1 for contact) of one forecast (H, ...)."""
        arr = self._check(values)
        return float(self.slacks(arr[None])[0])

    def admits(self, values: np.ndarray) -> bool:
        """Return whether the forecast is admissible (slack > 0)."""
        return self.slack(values) > 0.0

    def _check(self, values: np.ndarray) -> np.ndarray:
        ndim = 1 + len(self._trailing)
        last = self._trailing[-1] if self._trailing else None
        what = f"{self.name} clearances (H, {', '.join('M' if t is None else str(t) for t in self._trailing)})"
        return _validate.clearances(values, ndim, what, last)


def _pair_term(d: np.ndarray, rho: float) -> np.ndarray:
    # Per module: min over horizon of the larger terminal clearance; then the
    # worst module. (C, H, M, 2) -> (C,)
    c = d.shape[0]
    return d.max(axis=3).reshape(c, -1).min(axis=1) - rho


def _floor_term(d: np.ndarray, phi: float) -> np.ndarray:
    # Every terminal of every module, every horizon step. (C, H, M, 2) -> (C,)
    c = d.shape[0]
    return d.reshape(c, -1).min(axis=1) - phi


@register_predicate("Conjunctive", aliases=("conj",), occupancy=True,
                    help="unsafe iff both terminals of a pair are within rho")
@dataclass(frozen=True)
class Conjunctive(Predicate):
    """Unsafe iff both terminals of a pair are within rho: h = min_k max_j d_j(k) - rho."""

    rho: float = margin()
    name: ClassVar[str] = "conjunctive"

    def slacks(self, values: np.ndarray) -> np.ndarray:
        return _pair_term(values, self.rho)


@register_predicate("Two-site", aliases=("two-site", "twosite"), occupancy=True,
                    help="unsafe iff any terminal is within rho")
@dataclass(frozen=True)
class TwoSite(Predicate):
    """Unsafe iff any terminal is within rho: h = min_k min_j d_j(k) - rho."""

    rho: float = margin()
    name: ClassVar[str] = "two_site"

    def slacks(self, values: np.ndarray) -> np.ndarray:
        return _floor_term(values, self.rho)


@register_predicate("Composite",
                    help="conjunctive at rho per pair and a per-terminal floor phi")
@dataclass(frozen=True)
class Composite(Predicate):
    """Conjunctive term per pair at rho and a per-terminal floor phi <= rho: h = min of both.

    ``phi=None`` disables the floor (the conjunctive endpoint); ``phi == rho``
    is the two-site endpoint.
    """

    rho: float = margin()
    phi: float | None = param(None, unit="metres", low=0.0, arm="floor_m", help="per-terminal floor phi (none: no floor)")
    name: ClassVar[str] = "composite"

    def check(self) -> None:
        if self.phi is not None and self.phi > self.rho:
            raise ValueError(f"floor phi must not exceed the margin rho, got phi={self.phi!r} > rho={self.rho!r}")

    def slacks(self, values: np.ndarray) -> np.ndarray:
        h = _pair_term(values, self.rho)
        if self.phi is None:
            return h
        return np.minimum(h, _floor_term(values, self.phi))


@register_predicate("Single-terminal", aliases=("single",), occupancy=True,
                    help="keep-out around one terminal (baseline)")
@dataclass(frozen=True)
class SingleTerminal(Predicate):
    """Keep-out around one terminal: h = min_k d_(module, terminal)(k) - rho."""

    rho: float = margin()
    module: int = param(0, low=0, help="the module whose terminal is kept out")
    terminal: int = param(0, low=0, high=1, help="which terminal of the module")
    name: ClassVar[str] = "single_terminal"

    def slacks(self, values: np.ndarray) -> np.ndarray:
        if self.module >= values.shape[2]:
            raise ValueError(f"module {self.module} out of range for {values.shape[2]} module(s)")
        return values[:, :, self.module, self.terminal].min(axis=1) - self.rho


@dataclass(frozen=True)
class _RegionKeepOut(Predicate):
    rho: float = margin()
    _trailing: ClassVar[tuple[int | None, ...]] = (None,)

    def slacks(self, values: np.ndarray) -> np.ndarray:
        c = values.shape[0]
        return values.reshape(c, -1).min(axis=1) - self.rho


@register_predicate("Midpoint keep-out", occupancy=True, help="keep-out around each pair's midpoint (baseline)")
@dataclass(frozen=True)
class MidpointKeepOut(_RegionKeepOut):
    """Keep-out around each pair's midpoint: h = min_k min_m r_m(k) - rho; values (H, M)."""

    name: ClassVar[str] = "midpoint"
    query: ClassVar[str] = "midpoints"


@register_predicate("Gap box", aliases=("gapbox",), occupancy=True,
                    help="keep-out around a box spanning each pair's gap (baseline)")
@dataclass(frozen=True)
class GapBox(_RegionKeepOut):
    """Keep-out around a box spanning each pair's gap: h = min_k min_m r_m(k) - rho; values (H, M)."""

    name: ClassVar[str] = "gap_box"
    query: ClassVar[str] = "gaps"


@register_predicate("Contact monitor",
                    help="reject while the payload touches a module (baseline; no margin)")
@dataclass(frozen=True)
class ContactMonitor(Predicate):
    """Reject while the forecast payload touches anything but the gripper: h = -1 if so, else +1."""

    name: ClassVar[str] = "contact"
    query: ClassVar[str] = CONTACT
    _trailing: ClassVar[tuple[int | None, ...]] = ()

    def slacks(self, values: np.ndarray) -> np.ndarray:
        c = values.shape[0]
        return np.where(values.reshape(c, -1).any(axis=1), -1.0, 1.0)

    def _check(self, values: np.ndarray) -> np.ndarray:
        arr = np.asarray(values)
        if arr.ndim != 1 or arr.size == 0:
            raise ValueError(f"contact flags must be a non-empty 1-D array (H,), got shape {arr.shape}")
        return arr.astype(bool)
