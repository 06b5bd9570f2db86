"""Margin refinement: place extra frontier margins where the hazard rate changes most between grid margins.

The paper's caution: "a coarse margin grid initially suggested a 0.024
task-success advantage ... because the two-site baseline was tested only at
5 and 10 mm". After a frontier runs, :func:`refine_frontier` looks, in every
series (one predicate, floor and fallback on one workcell), at neighbouring
margins on the matched seeds, and bisects the interval whose hazard rates
differ most, until the frontier is resolved to one episode (no neighbouring
rates differ by more than 1/N) or K margins were added. Each refined margin
runs on the same seeds, in a run whose command is ``refine`` (the report
marks the arms that run placed).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ...arms import ArmConfig
from ...store import Store
from .common import Progress, RunResult, Settings, run_arms

REFINE_COMMAND = "refine"
#: Margins closer than this (m) are the same margin: bisection stops there.
MIN_STEP_M = 0.0005


@dataclass(frozen=True)
class Refinement:
    """One added margin: the arm, the interval it bisects, and the hazard rates at the interval's ends."""

    arm: ArmConfig
    between_m: tuple[float, float]
    rates: tuple[float, float]


def _series(arms: list[ArmConfig]) -> dict[tuple, list[ArmConfig]]:
    out: dict[tuple, list[ArmConfig]] = {}
    for a in arms:
        if a.filtered and a.margin_m is not None and a.noise_kind == "none":
            key = (a.workcell_digest or a.workcell, a.predicate, a.floor_m, a.fallback, str(sorted(a.fallback_params.items())))
            out.setdefault(key, []).append(a)
    return out


def _rate(tight: dict[int, float | None], seeds: list[int], allowance_m: float) -> float:
    return sum(1 for s in seeds if tight[s] is not None and tight[s] <= allowance_m) / len(seeds)


def next_refinement(store: Store, arms: list[ArmConfig], seeds: range, allowance_m: float) -> Refinement | None:
    """Return the margin to add next (the neighbouring pair with the largest hazard change), or None when resolved."""
    best: tuple[float, Refinement] | None = None
    for group in _series(arms).values():
        group = sorted(group, key=lambda a: a.margin_m)
        tights = [store.tightest_by_seed(store.arm_id(a)) for a in group]
        matched = sorted(set(seeds).intersection(*[set(t) for t in tights])) if tights else []
        if len(group) < 2 or not matched:
            continue
        rates = [_rate(t, matched, allowance_m) for t in tights]
        for i in range(len(group) - 1):
            lo, hi = group[i].margin_m, group[i + 1].margin_m
            gap = abs(rates[i] - rates[i + 1])
            if hi - lo < 2 * MIN_STEP_M or gap <= 1.0 / len(matched) + 1e-12:
                continue  # already resolved to one episode, or margins too close to split
            mid = round(0.5 * (lo + hi) / MIN_STEP_M) * MIN_STEP_M
            arm = replace(group[i], margin_m=mid)
            if group[i].floor_m is not None and group[i].floor_m > mid:
                continue
            cand = Refinement(arm, (lo, hi), (rates[i], rates[i + 1]))
            if best is None or gap > best[0]:
                best = (gap, cand)
    return None if best is None else best[1]


def refine_frontier(store: Store, arms: list[ArmConfig], settings: Settings, k: int, argv: list[str] = (),
                    progress: Progress | None = None) -> list[tuple[Refinement, RunResult]]:
    """Add up to ``k`` refined margins to the frontier ``arms`` (already run), running each on the same seeds."""
    done: list[tuple[Refinement, RunResult]] = []
    current = list(arms)
    for _ in range(k):
        r = next_refinement(store, current, settings.seeds, settings.allowance_m)
        if r is None:
            break
        result = run_arms(store, REFINE_COMMAND, list(argv), [r.arm], settings, progress)
        done.append((r, result))
        current.append(r.arm)
    return done
