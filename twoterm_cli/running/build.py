"""Build what an arm names: its runtime filter, its sensing noise, its offline occupancy evaluator.

The arm holds plain data (stored names and parameters); the registries in
:mod:`twoterm_cli.filter.registry` turn names into classes.
"""

from __future__ import annotations

from ..arms import ArmConfig
from ..control import FORECAST_GAIN_M
from ..filter import RuntimeFilter
from ..filter.registry import fallback, predicate
from ..providers.sensing import SensingNoise


def make_predicate(arm: ArmConfig):
    """Return the predicate object of a filtered arm."""
    return predicate(arm.predicate).make(arm.margin_m, arm.floor_m)


def fallback_params(name: str, **given) -> dict:
    """Return every parameter of fallback ``name`` (stored name), defaults filled in; raise if a value is bad."""
    obj = fallback(name).make(**given)
    return {k: v for k, v in obj.params().items() if k != "name"}


def make_fallback(arm: ArmConfig):
    """Return the fallback object of a filtered arm, from its stored parameters (older arms: some in ``extra``)."""
    entry = fallback(arm.fallback)
    return entry.make(**entry.stored(arm.fallback_params, arm.extra))


def forecast_gain(arm: ArmConfig):
    """Return the forecast gain the arm stored, or the controller's (arms stored before it was kept)."""
    return FORECAST_GAIN_M if arm.forecast_gain is None else arm.forecast_gain


def make_filter(arm: ArmConfig) -> RuntimeFilter | None:
    """Return the runtime filter of ``arm``, or None for the unfiltered arm."""
    if not arm.filtered:
        return None
    return RuntimeFilter(make_predicate(arm), make_fallback(arm), horizon=arm.horizon, gain=forecast_gain(arm))


def make_noise(arm: ArmConfig) -> SensingNoise:
    """Return the sensing-noise model of ``arm``."""
    return SensingNoise(arm.noise_kind, arm.noise_sigma_m)


def make_occupancy(arm: ArmConfig):
    """Return the offline occupancy evaluator an (unfiltered) arm asks for in ``extra['occupancy']``, or None."""
    pairs = arm.extra.get("occupancy")
    if not pairs:
        return None
    from ..rollout.episodes import Occupancy

    preds = {(p, m): predicate(p).make(m) for p, m in pairs}
    return Occupancy(preds, arm.horizon, forecast_gain(arm))
