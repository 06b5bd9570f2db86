"""Build the runtime filter, sensing noise and policy that an arm names."""

from __future__ import annotations

import difflib

from .arms import ArmConfig
from .control import FORECAST_GAIN_M
from .filter import (
    BarrierProjection, Composite, Conjunctive, ContactMonitor, GapBox, Hold, MidpointKeepOut, Retreat, RuntimeFilter,
    SampledSearch, SingleTerminal, TwoSite,
)
from .geometry import SensingNoise

_FALLBACK_CLASSES = {"hold": Hold, "retreat": Retreat, "sampled_search": SampledSearch, "barrier_projection": BarrierProjection}

#: Predicate names as stored in ``arms.predicate``, with the CLI's short aliases.
PREDICATES = ("conjunctive", "two_site", "composite", "single_terminal", "midpoint", "gap_box", "contact")
PREDICATE_ALIASES = {
    "conj": "conjunctive", "conjunctive": "conjunctive", "two-site": "two_site", "two_site": "two_site",
    "twosite": "two_site", "composite": "composite", "single": "single_terminal", "single-terminal": "single_terminal",
    "single_terminal": "single_terminal", "midpoint": "midpoint", "gap-box": "gap_box", "gap_box": "gap_box",
    "gapbox": "gap_box", "contact": "contact",
}
FALLBACKS = ("hold", "retreat", "sampled_search", "barrier_projection")
FALLBACK_ALIASES = {
    "hold": "hold", "retreat": "retreat", "search": "sampled_search", "sampled-search": "sampled_search",
    "sampled_search": "sampled_search", "barrier": "barrier_projection", "barrier-projection": "barrier_projection",
    "barrier_projection": "barrier_projection",
}


def _resolve(kind: str, name: str, aliases: dict[str, str]) -> str:
    key = name.strip().lower()
    if key in aliases:
        return aliases[key]
    near = difflib.get_close_matches(key, sorted(aliases), n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    raise ValueError(f"unknown {kind} {name!r}{hint}; choose from {', '.join(sorted(set(aliases)))}")


def predicate_name(name: str) -> str:
    """Return the stored predicate name for a CLI or stored name; raise ValueError with a suggestion."""
    return _resolve("predicate", name, PREDICATE_ALIASES)


def fallback_name(name: str) -> str:
    """Return the stored fallback name for a CLI or stored name; raise ValueError with a suggestion."""
    return _resolve("fallback", name, FALLBACK_ALIASES)


def make_predicate(arm: ArmConfig):
    """Return the predicate object of a filtered arm."""
    p, rho = arm.predicate, arm.margin_m
    if p == "conjunctive":
        return Conjunctive(rho)
    if p == "two_site":
        return TwoSite(rho)
    if p == "composite":
        return Composite(rho, arm.floor_m)
    if p == "single_terminal":
        return SingleTerminal(rho)
    if p == "midpoint":
        return MidpointKeepOut(rho)
    if p == "gap_box":
        return GapBox(rho)
    if p == "contact":
        return ContactMonitor()
    raise ValueError(f"unknown predicate {p!r}")


def fallback_params(name: str, **given) -> dict:
    """Return every parameter of fallback ``name`` (stored name), defaults filled in; raise ValueError if bad."""
    try:
        obj = _FALLBACK_CLASSES[name](**given)
    except TypeError as exc:
        raise ValueError(f"fallback {name}: {exc}") from None
    return {k: v for k, v in obj.params().items() if k != "name"}


def make_fallback(arm: ArmConfig):
    """Return the fallback object of a filtered arm, from its stored parameters.

    Arms stored before the parameters were resolved kept them in ``extra``.
    """
    params = dict(arm.fallback_params)
    if not params:
        legacy = {"sampled_search": ("to_boundary",), "barrier_projection": ("alpha",)}.get(arm.fallback, ())
        params = {k: arm.extra[k] for k in legacy if k in arm.extra}
    return _FALLBACK_CLASSES[arm.fallback](**params)


def make_filter(arm: ArmConfig) -> RuntimeFilter | None:
    """Return the runtime filter of ``arm``, or None for the unfiltered arm."""
    if not arm.filtered:
        return None
    gain = FORECAST_GAIN_M if arm.forecast_gain is None else arm.forecast_gain
    return RuntimeFilter(make_predicate(arm), make_fallback(arm), horizon=arm.horizon, gain=gain)


def make_noise(arm: ArmConfig) -> SensingNoise:
    """Return the sensing-noise model of ``arm``."""
    return SensingNoise(arm.noise_kind, arm.noise_sigma_m)
