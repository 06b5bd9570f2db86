"""Read arms, episodes and per-arm step aggregates from the store."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from sqlalchemy import Integer, case, func, select

from ...arms import ArmConfig
from ...store import Arm, Episode, PredicateActivation, Run, Step, Store

#: runs.command of the runs that place refined margins: experiments/refine.py's REFINE_COMMAND, repeated so
#: that reading a report does not import the experiment package (and the simulator behind it).
REFINE_COMMAND = "refine"


@dataclass(frozen=True)
class EpisodeSummary:
    """One stored ok episode: what the tables need."""

    success: bool
    tightest_m: float | None
    steps: int
    interventions: int
    tightest_contact_m: float | None = None  # over the steps in contact; None: never in contact
    no_direction: int = 0  # barrier-projection interventions that found no correction and held
    held: int = 0  # interventions whose executed translation was (almost) removed
    forecast_err_median_m: float | None = None
    forecast_err_p90_m: float | None = None

    def hazard(self, allowance_m: float) -> bool:
        """Return whether some pair's larger clearance was <= allowance_m at some step."""
        return self.tightest_m is not None and self.tightest_m <= allowance_m

    def contact_free_hazard(self, allowance_m: float) -> bool:
        """Return whether the episode is a hazard and no step of it within the allowance was in contact."""
        return self.hazard(allowance_m) and (self.tightest_contact_m is None or self.tightest_contact_m > allowance_m)


@dataclass
class ArmData:
    """An arm with its ok episodes by seed and its step aggregates.

    ``n`` (ok episodes) and ``errors`` (episodes that ended in a simulation
    error) are properties; every rate and statistic is a method:
    ``success_rate()``, ``hazard_rate(allowance_m)``, ``intervention_rate()``,
    ``contact_free_share(allowance_m)``, ``interventions()``, ``total_steps()``,
    ``held_steps()``, ``no_direction_steps()``, ``tightest_m()``,
    ``forecast_error_m()``, ``success_by_seed()``, ``hazard_by_seed(allowance_m)``.
    """

    id: int
    config: ArmConfig
    episodes: dict[int, EpisodeSummary]
    error_seeds: set[int] = field(default_factory=set)  # seeds whose episode ended in a simulation error
    activations: dict[tuple[str, float], int] = field(default_factory=dict)
    activation_seeds: dict[int, dict] = field(default_factory=dict)  # per seed: {(predicate, margin): steps}
    refined: bool = False  # a margin refinement (frontier --refine, runs.command 'refine') placed this arm

    def __repr__(self) -> str:
        # The generated repr prints every episode and activation; one line says which arm this is.
        c = self.config
        return (f"ArmData(id={self.id}, {c.label()!r}, workcell={c.workcell!r}, policy={c.policy!r}, n={self.n}, "
                f"errors={self.errors}{', refined' if self.refined else ''})")

    @property
    def n(self) -> int:
        return len(self.episodes)

    @property
    def errors(self) -> int:
        return len(self.error_seeds)

    # One style: the arm's episode counts (n, errors) are properties; everything computed from its episodes (rates,
    # shares, step counts, the tightest clearance) is a method, since some of them need the allowance.
    def no_direction_steps(self) -> int:
        return sum(e.no_direction for e in self.episodes.values())

    def held_steps(self) -> int:
        return sum(e.held for e in self.episodes.values())

    def restrict(self, seeds: set[int]) -> "ArmData":
        """Return this arm with only the episodes (and occupancy counts) of ``seeds``."""
        act: dict = {}
        for s, counts in self.activation_seeds.items():
            if s in seeds:
                for k, n in counts.items():
                    act[k] = act.get(k, 0) + n
        return ArmData(self.id, self.config, {s: e for s, e in self.episodes.items() if s in seeds},
                       self.error_seeds & seeds, act, {s: c for s, c in self.activation_seeds.items() if s in seeds},
                       self.refined)

    def contact_free_share(self, allowance_m: float) -> float:
        """Return the share of hazard episodes in which no step within the allowance was in contact (NaN if none)."""
        hz = [e for e in self.episodes.values() if e.hazard(allowance_m)]
        return sum(e.contact_free_hazard(allowance_m) for e in hz) / len(hz) if hz else float("nan")

    def forecast_error_m(self) -> tuple[float | None, float | None]:
        """Return the medians over episodes of the one-step forecast error's median and 90th percentile."""
        med = [e.forecast_err_median_m for e in self.episodes.values() if e.forecast_err_median_m is not None]
        p90 = [e.forecast_err_p90_m for e in self.episodes.values() if e.forecast_err_p90_m is not None]
        if not med:
            return None, None
        import statistics

        return statistics.median(med), statistics.median(p90)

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


def _baselines(s, arms: dict[int, ArmData]) -> dict[int, ArmData]:
    """Return the unfiltered arms the filtered ``arms`` are compared with that are not among them.

    A run that reuses a stored unfiltered arm (an earlier frontier ran it on
    the same seeds) records no episode for it; its filtered arms are still
    compared with it. The baseline of an arm is the unfiltered arm with the
    same trunk (workcell content, policy, step cap, backend), without offline
    occupancy when one exists.
    """
    want = {a.config.trunk_key() for a in arms.values() if a.config.filtered}
    have = {a.config.trunk_key() for a in arms.values() if not a.config.filtered}
    found: dict[tuple, list[ArmData]] = {}
    for i, j in s.execute(select(Arm.id, Arm.config_json).where(Arm.predicate == "none").order_by(Arm.id)):
        if i in arms:
            continue
        c = ArmConfig.from_json(j)
        key = c.trunk_key()
        if key in want and key not in have:
            found.setdefault(key, []).append(ArmData(i, c, {}))
    out = {}
    for cands in found.values():
        plain = [a for a in cands if "occupancy" not in a.config.extra]
        a = (plain or cands)[0]
        out[a.id] = a
    return out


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
        if run is not None:
            arms.update(_baselines(s, arms))
        ids = list(arms)
        for (a,) in s.execute(select(Episode.arm_id).join(Run, Episode.run_id == Run.id)
                              .where(Episode.arm_id.in_(ids), Run.command == REFINE_COMMAND).distinct()):
            arms[a].refined = True
        rows = s.execute(
            select(Episode.id, Episode.arm_id, Episode.seed, Episode.status, Episode.success, Episode.tightest_clearance_m,
                   Episode.steps, Episode.interventions, Episode.tightest_contact_m, Episode.forecast_err_median_m,
                   Episode.forecast_err_p90_m).where(Episode.arm_id.in_(ids))
        )
        ok: dict[int, tuple[int, int]] = {}
        raw: dict[int, tuple] = {}
        for ep, a, seed, status, succ, tight, steps, interv, tc, fm, fp in rows:
            if seeds is not None and seed not in seeds:
                continue
            if status != "ok":
                arms[a].error_seeds.add(seed)
                continue
            ok[ep] = (a, seed)
            raw[ep] = (bool(succ), tight, steps, interv, tc, fm, fp)
        # Per episode, so that restricting an arm to matched seeds restricts these too.
        detail: dict[int, tuple[int, int]] = {}
        agg = s.execute(
            select(Step.episode_id,
                   func.sum(case((Step.no_direction.is_(True), 1), else_=0).cast(Integer)),
                   func.sum(case((Step.fallback_held.is_(True), 1), else_=0).cast(Integer)))
            .join(Episode, Step.episode_id == Episode.id)
            .where(Episode.arm_id.in_(ids), Episode.status == "ok", Step.rejected.is_(True))
            .group_by(Step.episode_id)
        )
        for ep, nodir, held in agg:
            detail[ep] = (int(nodir or 0), int(held or 0))
        for ep, (a, seed) in ok.items():
            succ, tight, steps, interv, tc, fm, fp = raw[ep]
            nd, held = detail.get(ep, (0, 0))
            arms[a].episodes[seed] = EpisodeSummary(succ, tight, steps, interv, tc, nd, held, fm, fp)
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
            arms[a].activation_seeds.setdefault(seed, {})[(p, m)] = int(n)
    return list(arms.values())


def noise_operating_points(arms: list[ArmData]) -> dict[tuple, list[ArmData]]:
    """Return the filtered arms by operating point (predicate, margin, floor, fallback), keeping points with a biased arm.

    The sensing-error table and figure both compare, at one operating point,
    the exact-geometry arm with its biased ones.
    """
    ops: dict[tuple, list[ArmData]] = {}
    for a in arms:
        c = a.config
        if c.filtered:
            ops.setdefault((c.predicate, c.margin_m, c.floor_m, c.fallback), []).append(a)
    return {k: v for k, v in ops.items() if any(a.config.noise_kind != "none" for a in v)}


def pooled_activations(arms: list[ArmData]) -> tuple[int, dict[tuple[str, float], int], list[float]]:
    """Return the control steps, active steps per (predicate, margin) and the margins, pooled over arms with activations.

    The occupancy table and figure both pool the offline activations this way.
    """
    arms = [a for a in arms if a.activations]
    totals: dict[tuple[str, float], int] = {}
    for a in arms:
        for k, n in a.activations.items():
            totals[k] = totals.get(k, 0) + n
    return sum(a.total_steps() for a in arms), totals, sorted({m for _, m in totals})


def frontier_arms(arms: list[ArmData]) -> list[ArmData]:
    """Return the arms a frontier figure (and the frontier table, with :func:`off_frontier_arms`) shows.

    The unfiltered arm and the margin sweeps.
    A series is a (predicate, fallback) on exact geometry; it belongs to the
    frontier when it sweeps margins or floors (two or more points), or when
    its fallback is the predicate's main one (the one with most points; retreat
    on a tie). Fallback-comparison arms at a single operating point, sensing
    error arms and the margin-less contact monitor have figures of their own.
    """
    plain = [a for a in arms if a.config.noise_kind == "none" and a.n]
    pts: dict[tuple, set] = defaultdict(set)
    for a in plain:
        c = a.config
        if c.filtered and c.margin_m is not None:
            pts[(c.predicate, c.fallback)].add((c.margin_m, c.floor_m))
    main: dict[str, str] = {}
    for (p, f), s in pts.items():
        cur = main.get(p)
        if cur is None or (len(s), f == "retreat") > (len(pts[(p, cur)]), cur == "retreat"):
            main[p] = f
    keep = {k for k, s in pts.items() if len(s) >= 2 or main.get(k[0]) == k[1]}
    return [a for a in plain if not a.config.filtered or (a.config.predicate, a.config.fallback) in keep]


def off_frontier_arms(arms: list[ArmData]) -> list[ArmData]:
    """Return the exact-geometry filtered arms that neither the frontier nor the fallback figure draws (the contact monitor)."""
    on = {a.id for a in frontier_arms(arms)}
    points: dict[tuple, set] = defaultdict(set)
    for a in arms:
        c = a.config
        if c.filtered and c.noise_kind == "none":
            points[(c.predicate, c.margin_m, c.floor_m)].add(c.fallback)
    return [a for a in arms if a.n and a.config.filtered and a.config.noise_kind == "none" and a.id not in on
            and len(points[(a.config.predicate, a.config.margin_m, a.config.floor_m)]) < 2]
