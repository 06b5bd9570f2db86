"""Read arms, episodes and per-arm step aggregates from the store."""

from __future__ import annotations

from dataclasses import dataclass, field

from sqlalchemy import Integer, case, func, select

from ..arms import ArmConfig
from ..store import Arm, Episode, PredicateActivation, Step, Store


@dataclass(frozen=True)
class EpisodeSummary:
    """One stored ok episode: what the tables need."""

    success: bool
    tightest_m: float | None
    steps: int
    interventions: int

    def hazard(self, allowance_m: float) -> bool:
        """Return whether some pair's larger clearance was <= allowance_m at some step."""
        return self.tightest_m is not None and self.tightest_m <= allowance_m


@dataclass
class ArmData:
    """An arm with its ok episodes by seed and its step aggregates."""

    id: int
    config: ArmConfig
    episodes: dict[int, EpisodeSummary]
    errors: int = 0
    no_direction_steps: int = 0
    held_steps: int = 0
    activations: dict[tuple[str, float], int] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.episodes)

    def success_by_seed(self) -> dict[int, bool]:
        return {s: e.success for s, e in self.episodes.items()}

    def hazard_by_seed(self, allowance_m: float) -> dict[int, bool]:
        return {s: e.hazard(allowance_m) for s, e in self.episodes.items()}

    def success_rate(self) -> float:
        return sum(e.success for e in self.episodes.values()) / self.n if self.n else float("nan")

    def hazard_rate(self, allowance_m: float) -> float:
        return sum(e.hazard(allowance_m) for e in self.episodes.values()) / self.n if self.n else float("nan")

    def intervention_rate(self) -> float:
        steps = sum(e.steps for e in self.episodes.values())
        return sum(e.interventions for e in self.episodes.values()) / steps if steps else float("nan")

    def interventions(self) -> int:
        return sum(e.interventions for e in self.episodes.values())

    def total_steps(self) -> int:
        return sum(e.steps for e in self.episodes.values())

    def tightest_m(self) -> float | None:
        vals = [e.tightest_m for e in self.episodes.values() if e.tightest_m is not None]
        return min(vals) if vals else None


def load_arms(store: Store, workcell: str | None = None, policy: str | None = None, run: int | None = None,
              arm_ids: list[int] | None = None, seeds: set[int] | None = None) -> list[ArmData]:
    """Return the arms matching the filters, each with its ok episodes (optionally only ``seeds``)."""
    with store.session() as s:
        q = select(Arm.id, Arm.config_json)
        if workcell:
            q = q.where(Arm.workcell == workcell)
        if policy:
            q = q.where(Arm.policy == policy)
        if arm_ids is not None:
            q = q.where(Arm.id.in_(list(arm_ids)))
        if run is not None:
            q = q.where(Arm.id.in_(select(Episode.arm_id).where(Episode.run_id == run)))
        arms = {i: ArmData(i, ArmConfig.from_json(j), {}) for i, j in s.execute(q.order_by(Arm.id))}
        if not arms:
            return []
        ids = list(arms)
        rows = s.execute(
            select(Episode.arm_id, Episode.seed, Episode.status, Episode.success, Episode.tightest_clearance_m,
                   Episode.steps, Episode.interventions).where(Episode.arm_id.in_(ids))
        )
        for a, seed, status, succ, tight, steps, interv in rows:
            if seeds is not None and seed not in seeds:
                continue
            if status != "ok":
                arms[a].errors += 1
                continue
            arms[a].episodes[seed] = EpisodeSummary(bool(succ), tight, steps, interv)
        agg = s.execute(
            select(Episode.arm_id,
                   func.sum(case((Step.no_direction.is_(True), 1), else_=0).cast(Integer)),
                   func.sum(case((Step.fallback_held.is_(True), 1), else_=0).cast(Integer)))
            .join(Step, Step.episode_id == Episode.id)
            .where(Episode.arm_id.in_(ids), Episode.status == "ok", Step.rejected.is_(True))
            .group_by(Episode.arm_id)
        )
        for a, nodir, held in agg:
            arms[a].no_direction_steps = int(nodir or 0)
            arms[a].held_steps = int(held or 0)
        act = s.execute(
            select(Episode.arm_id, Episode.seed, PredicateActivation.predicate, PredicateActivation.margin_m,
                   PredicateActivation.active_steps)
            .join(PredicateActivation, PredicateActivation.episode_id == Episode.id)
            .where(Episode.arm_id.in_(ids), Episode.status == "ok")
        )
        for a, seed, p, m, n in act:
            if seeds is not None and seed not in seeds:
                continue
            arms[a].activations[(p, m)] = arms[a].activations.get((p, m), 0) + int(n)
    return list(arms.values())
