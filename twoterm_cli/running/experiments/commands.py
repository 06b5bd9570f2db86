"""The five experiments: each validates its options and plans its arms on shared seeds.

Planning touches nothing, so bad input fails before a database is opened;
:func:`run_plan` then runs the plan through the store's single writer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...arms import ArmConfig
from ...control import FORECAST_GAIN_M
from ..build import fallback_params
from ...filter import registry
from ...policies.registry import policy_digest
from ...store import Store
from ...store.provenance import Provenance
from ...workcells.spec import WorkcellSpec
from .common import ExperimentError, Progress, RunResult, Settings, run_arms


@dataclass(frozen=True)
class Plan:
    """What a command will run: its name and its arms on the settings' seeds."""

    command: str
    arms: list[ArmConfig]
    settings: Settings
    notes: tuple[str, ...] = ()  # what the command line should say before it runs (never an error)


def _composite_notes(arms: list[ArmConfig]) -> tuple[str, ...]:
    # The paper's composite without its floor is the conjunctive endpoint: legitimate, but easy to ask for by mistake.
    if any(a.predicate == "composite" and a.floor_m is None for a in arms):
        return ("composite without a floor is the conjunctive endpoint (the same admissible set as conjunctive at "
                "each margin); add --floor MM (or --floors) for a floor",)
    return ()


def run_plan(store: Store, plan: Plan, argv: list[str] = (), progress: Progress | None = None,
             provenance: Provenance | None = None) -> RunResult:
    """Run a plan, skipping (arm, seed) pairs already stored ok; return the run (its row records ``provenance``)."""
    return run_arms(store, plan.command, list(argv), plan.arms, plan.settings, progress, provenance=provenance)

def predicate_name(name: str) -> str:
    """Return the stored predicate name for a CLI or stored name; raise UnknownName with a suggestion."""
    return registry.predicate(name).name


def fallback_name(name: str) -> str:
    """Return the stored fallback name for a CLI or stored name; raise UnknownName with a suggestion."""
    return registry.fallback(name).name


def pred_needs_margin(predicate: str) -> bool:
    """Return whether a predicate takes a margin."""
    return registry.predicate(predicate).takes_margin


def _margin(value_m: float, what: str = "--margin") -> float:
    if value_m is None or not math.isfinite(value_m) or value_m <= 0:
        shown = "none" if value_m is None else f"{value_m * 1000:g}"
        raise ExperimentError(f"{what} must be > 0 mm, got {shown}")
    return float(value_m)


def _arm(s: Settings, spec: WorkcellSpec, predicate: str = "none", margin_m: float | None = None,
         floor_m: float | None = None, fallback: str | None = None, fallback_opts: dict | None = None,
         noise_kind: str = "none", noise_sigma_m: float = 0.0, extra: dict | None = None) -> ArmConfig:
    """Return an arm on ``spec`` with its whole identity filled in from the settings."""
    policy = s.policy_for(spec)
    if predicate != "none" and not registry.predicate(predicate).takes_margin:
        margin_m = None
    filtered = predicate != "none"
    extra = {**_policy_extra(s), **(extra or {})}
    return ArmConfig(
        workcell=spec.name, policy=policy, predicate=predicate, margin_m=margin_m, floor_m=floor_m, fallback=fallback,
        horizon=s.horizon, noise_kind=noise_kind, noise_sigma_m=noise_sigma_m, extra=extra,
        fallback_params=fallback_params(fallback, **(fallback_opts or {})) if filtered else {},
        workcell_spec=spec.to_data(), policy_digest=policy_digest(policy, spec), max_steps=s.max_steps_for(spec),
        backend=s.backend_for(policy),
        forecast_gain=FORECAST_GAIN_M.tolist() if filtered or "occupancy" in extra else None,
    )


def _policy_extra(s: Settings) -> dict:
    # Options that change what a policy does are part of the arm's identity.
    opts = dict(s.policy_options)
    return {k: opts[k] for k in ("unnorm_key", "instruction", "center_crop") if opts.get(k) is not None}


def _check_filter(predicate: str, margins_m: list[float], floors_m: list[float | None], option: str = "--margin") -> str:
    entry = registry.predicate(predicate)
    pred = entry.name
    if not entry.takes_margin:
        given = [m for m in margins_m if m is not None]
        if given:
            shown = ",".join(f"{m * 1000:g}" for m in given)
            raise ExperimentError(f"--predicate {predicate} takes no margin (the contact monitor rejects any contact); got {option} {shown}")
    else:
        for m in margins_m:
            _margin(m, option)
    if any(f is not None for f in floors_m):
        if not entry.takes_floor:
            takes = ", ".join(e.name for e in registry.PREDICATES.values() if e.takes_floor)
            raise ExperimentError(f"--floor applies only to --predicate {takes}, not {predicate!r}")
        for f in floors_m:
            if f is not None and (not math.isfinite(f) or f < 0):
                raise ExperimentError(f"--floor must be >= 0 mm, got {f * 1000:g}")
            for m in margins_m:
                if f is not None and f > m:
                    raise ExperimentError(f"--floor {f * 1000:g} mm exceeds the margin {m * 1000:g} mm (the floor must not exceed the margin)")
    return pred


def reach(settings: Settings) -> Plan:
    """Plan the unfiltered policy on every workcell given (the hazard-reachability table)."""
    settings.validate()
    return Plan("reach", [_arm(settings, w) for w in settings.specs()], settings)


def occupancy(settings: Settings, margins_m: list[float]) -> Plan:
    """Plan unfiltered runs with every occupancy predicate evaluated offline at every step at each margin."""
    settings.validate()
    if not margins_m:
        raise ExperimentError("--margins needs at least one value")
    for m in margins_m:
        _margin(m, "--margins")
    occ = tuple((p, float(m)) for p in registry.occupancy_predicates() for m in margins_m)
    arms = [_arm(settings, w, extra={"occupancy": [list(x) for x in occ]}) for w in settings.specs()]
    return Plan("occupancy", arms, settings)


def _fallback_params(fallbacks: list[str], params, legacy: dict | None = None) -> dict[str, dict]:
    """Return {fallback: its parameter values} for the fallbacks run, checked against their declarations.

    ``params``: {name or FALLBACK.name: value} or :class:`~twoterm_cli.filter.registry.Given`
    items (the command line's ``--fallback-param``); ``legacy``: the older
    keywords (``alpha``, ``barrier_iterations``, ``search_to_boundary``),
    each a parameter's declared ``alias``.
    """
    items = registry.given(params)
    table = registry.aliases()
    for k, v in (legacy or {}).items():
        if k not in table:
            raise TypeError(f"unexpected keyword argument {k!r}")
        fb, p = table[k]
        items.append(registry.Given(f"--{k.replace('_', '-')}", f"{fb}.{p.name}", v))
    return registry.resolve_params(fallbacks, items)


def frontier(settings: Settings, predicate: str, margins_m: list[float], floors_m: list[float | None] = (None,),
             fallback: str = "retreat", fallback_opts=None) -> Plan:
    """Plan one arm per margin (and floor) plus the unfiltered arm, all on the same seeds.

    ``fallback_opts``: the fallback's parameters ({name: value}, or the command line's given values).
    """
    settings.validate()
    floors = list(floors_m) or [None]
    pred = _check_filter(predicate, list(margins_m), floors, "--margins")
    fb = fallback_name(fallback)
    opts = _fallback_params([fb], fallback_opts)[fb]
    takes_margin = registry.predicate(pred).takes_margin
    if not margins_m and takes_margin:
        raise ExperimentError("--margins needs at least one value")
    arms: list[ArmConfig] = []
    for w in settings.specs():
        arms.append(_arm(settings, w))
        for m in (margins_m if takes_margin else [None]):
            for f in floors:
                if f is not None and m is not None and f > m:
                    continue
                arms.append(_arm(settings, w, pred, m, f, fb, opts))
    arms = _unique(arms)
    return Plan("frontier", arms, settings, _composite_notes(arms))


def fallback(settings: Settings, predicate: str, margin_m: float | None, fallbacks: list[str],
             floor_m: float | None = None, fallback_opts=None, **legacy) -> Plan:
    """Plan one arm per fallback at a fixed predicate and margin, plus the unfiltered arm.

    ``fallback_opts``: {name or FALLBACK.name: value} (or the command
    line's given values); a name applies to every listed fallback that
    declares it. The older keywords (``alpha=``, ``barrier_iterations=``,
    ``search_to_boundary=``) still work: each is a parameter's declared alias.
    """
    settings.validate()
    pred = _check_filter(predicate, [margin_m], [floor_m])
    fbs = [fallback_name(f) for f in fallbacks]
    if not fbs:
        raise ExperimentError("--fallbacks needs at least one value")
    # A parameter of a fallback that is not run would be silently ignored: refused there.
    opts = _fallback_params(fbs, fallback_opts, legacy)
    arms: list[ArmConfig] = []
    for w in settings.specs():
        arms.append(_arm(settings, w))
        for fb in fbs:
            arms.append(_arm(settings, w, pred, margin_m, floor_m, fb, opts[fb]))
    arms = _unique(arms)
    return Plan("fallback", arms, settings, _composite_notes(arms))


def noise(settings: Settings, predicate: str, margin_m: float, terminal_sigmas_m: list[float],
          payload_sigmas_m: list[float], floor_m: float | None = None, fallback: str = "retreat",
          fallback_opts=None) -> Plan:
    """Plan the exact-geometry arm and one arm per sensing perturbation, plus the unfiltered arm."""
    settings.validate()
    pred = _check_filter(predicate, [margin_m], [floor_m])
    fb = fallback_name(fallback)
    opts = _fallback_params([fb], fallback_opts)[fb]
    for s in [*terminal_sigmas_m, *payload_sigmas_m]:
        if not math.isfinite(s) or s <= 0:
            raise ExperimentError(f"sensing sigma must be > 0 mm, got {s * 1000:g}")
    arms: list[ArmConfig] = []
    for w in settings.specs():
        arms.append(_arm(settings, w))
        arms.append(_arm(settings, w, pred, margin_m, floor_m, fb, opts))
        for s in terminal_sigmas_m:
            arms.append(_arm(settings, w, pred, margin_m, floor_m, fb, opts, noise_kind="terminal", noise_sigma_m=float(s)))
        for s in payload_sigmas_m:
            arms.append(_arm(settings, w, pred, margin_m, floor_m, fb, opts, noise_kind="payload", noise_sigma_m=float(s)))
    arms = _unique(arms)
    return Plan("noise", arms, settings, _composite_notes(arms))


def _unique(arms: list[ArmConfig]) -> list[ArmConfig]:
    seen, out = set(), []
    for a in arms:
        if a.config_hash not in seen:
            seen.add(a.config_hash)
            out.append(a)
    return out
