"""Studies: a protocol file of experiments, validated whole, planned into one set of arms, run as one.

A protocol (TOML) lists experiments, each of a kind (reach, occupancy,
baselines, frontier, fallback, noise) with its workcells, policy, predicates,
margins, fallbacks, noise levels and episode count. The whole file is
validated before anything runs; every problem names the file, the
experiment and the field. Planning turns each experiment into arms with the
experiment commands' own planners, and the study runs the union of their
arms through one :func:`run_arms`: an arm two experiments share (the same
configuration on the same seeds, such as an unfiltered arm) runs once, and
every arm on one workcell shares its unfiltered trunk with the others.

``paper`` is the built-in protocol that reproduces the tables and figures of
the paper's Experiments section (``twoterm_cli/protocols/paper.toml``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..._resources import protocols_dir
from ...arms import ArmConfig
from ...errors import InputError, TwotermError, suggest
from ..executor import WorkerState, group_by_trunk
from ...filter import registry
from ...store import Store
from ...workcells.spec import loads_toml, read_text
from .commands import Plan, fallback, frontier, noise, occupancy, reach
from .common import Progress, RunResult, Settings, plan_tasks, run_arms

KINDS = ("reach", "occupancy", "baselines", "frontier", "fallback", "noise")
_COMMON = {"name", "kind", "title", "workcells", "policy", "episodes", "allowance_mm"}
#: A fallback's parameters: ``fallback_params = {alpha = 0.25}`` (every fallback of the experiment that
#: declares it) or ``{barrier_projection = {alpha = 0.25}}``; the fallback kind also takes each
#: parameter's declared alias as a key of its own (``alpha``, ``barrier_iterations``, ``search_to_boundary``).
_FALLBACK_ALIASES = set(registry.aliases())
_FIELDS = {
    "reach": set(),
    "occupancy": {"margins_mm"},
    "baselines": {"margins_mm", "fallback", "fallback_params"},  # margins_mm: a table {predicate = [margins]}
    "frontier": {"predicate", "margins_mm", "floors_mm", "fallback", "fallback_params"},
    "fallback": {"predicate", "margin_mm", "floor_mm", "fallbacks", "fallback_params"} | _FALLBACK_ALIASES,
    "noise": {"predicate", "margin_mm", "floor_mm", "terminal_sigma_mm", "payload_sigma_mm", "fallback", "fallback_params"},
}
_REQUIRED = {"reach": set(), "occupancy": {"margins_mm"}, "baselines": {"margins_mm"}, "frontier": {"predicate", "margins_mm"},
             "fallback": {"predicate", "fallbacks"}, "noise": {"predicate", "margin_mm"}}
_TOP = {"name", "description", "allowance_mm", "episodes", "experiment", "claims"}
#: ``[claims]``: the claims the study ends with (``file``: a built-in claims name or a path; ``scenes``: the scene
#: source the claims file maps its workcells to, e.g. ``libero``); default the built-in ``paper``, home-built.
_CLAIMS = {"file", "scenes"}


class ProtocolError(InputError):
    """A study protocol file is unreadable or invalid; the message names the file, experiment and field."""


@dataclass(frozen=True)
class Experiment:
    """One experiment of a protocol, as written (lengths in mm, as the file gives them)."""

    name: str
    kind: str
    title: str
    workcells: tuple[str, ...]
    episodes: int
    allowance_mm: float
    params: dict = field(default_factory=dict)
    policy: str | None = None


@dataclass(frozen=True)
class Protocol:
    """A validated protocol: its name, description and experiments."""

    name: str
    description: str
    source: str
    experiments: tuple[Experiment, ...]
    claims: str = "paper"  # the claims file the study ends with (built-in name or path)
    claims_scenes: str | None = None  # its scene table the claims are read in (None: the home-built workcells)


@dataclass
class StudyPlan:
    """A protocol planned: each experiment's plan, and the union of their arms with each arm's seeds."""

    protocol: Protocol
    plans: list[tuple[Experiment, Plan]]
    arms: list[ArmConfig]  # unique, first-seen order
    seeds: dict[str, range]  # config hash -> seeds it runs (the widest asked for)
    members: dict[str, list[str]]  # config hash -> names of the experiments that use the arm
    settings: Settings  # the run-wide settings (workers, backend, sharing)

    @property
    def episodes(self) -> int:
        """Return the (arm, seed) episodes the study needs in all."""
        return sum(len(self.seeds[a.config_hash]) for a in self.arms)

    def shared_arms(self) -> list[ArmConfig]:
        """Return the arms more than one experiment uses (each runs once)."""
        return [a for a in self.arms if len(self.members[a.config_hash]) > 1]


# -- loading -------------------------------------------------------------------------------------------


class _Problems:
    def __init__(self, source: str):
        self.source = source
        self.items: list[str] = []

    def add(self, where: str, msg: str) -> None:
        self.items.append(f"{where}: {msg}")

    def raise_if_any(self) -> None:
        if len(self.items) == 1:
            raise ProtocolError(f"{self.source}: {self.items[0]}")
        if self.items:
            raise ProtocolError(f"{self.source}: {len(self.items)} problems:\n" + "\n".join(f"  - {p}" for p in self.items))


def _shown(v: Any) -> str:
    """Return repr(v) cut to 60 characters: a message line names a bad value, it does not echo a megabyte of it."""
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(_number(x) for x in v)


def _check_types(p: _Problems, where: str, e: dict) -> None:
    kinds = {
        # baselines: a table {predicate = [margins]}; a predicate without a margin (contact) takes [].
        "margins_mm": lambda v: _numbers(v) or (e.get("kind") == "baselines" and isinstance(v, dict) and bool(v)
                                                and all(_numbers(m) or m == [] for m in v.values())),
        # floors_mm: "none" is the composite without its floor (the conjunctive endpoint of a floor sweep).
        "floors_mm": lambda v: isinstance(v, list) and bool(v) and all(_number(x) or x == "none" for x in v),
        "terminal_sigma_mm": _numbers, "payload_sigma_mm": _numbers,
        "margin_mm": _number, "floor_mm": _number, "allowance_mm": _number,
        "episodes": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1,
        # The values are checked against the fallbacks' declarations when the experiment is planned.
        "fallback_params": lambda v: isinstance(v, dict),
        "workcells": lambda v: isinstance(v, list) and bool(v) and all(isinstance(w, str) and w for w in v),
        "fallbacks": lambda v: isinstance(v, list) and bool(v) and all(isinstance(f, str) for f in v),
        "predicate": lambda v: isinstance(v, str) and bool(v), "fallback": lambda v: isinstance(v, str) and bool(v),
        "policy": lambda v: isinstance(v, str) and bool(v), "title": lambda v: isinstance(v, str),
        "name": lambda v: isinstance(v, str) and bool(v.strip()),
    }
    for k, ok in kinds.items():
        if k in e and not ok(e[k]):
            p.add(f"{where}.{k}", f"invalid value {_shown(e[k])}")


def _workcells(v: Any) -> tuple[str, ...]:
    # An invalid value is already listed as a problem; the experiment is kept (with none) so the rest are checked too.
    return tuple(v) if isinstance(v, list) and all(isinstance(w, str) for w in v) else ()


def parse_protocol(data: dict, source: str) -> Protocol:
    """Return the validated protocol of a parsed TOML document; raise ProtocolError listing every problem."""
    p = _Problems(source)
    for k in data:
        if k not in _TOP:
            p.add(k, f"unknown field{suggest(k, _TOP)}")
    for k in ("name", "description"):
        if k in data and not isinstance(data[k], str):
            p.add(k, f"must be a string, got {_shown(data[k])}")
    default_episodes = data.get("episodes", 192)
    default_allowance = data.get("allowance_mm", 20.0)
    if not (isinstance(default_episodes, int) and not isinstance(default_episodes, bool) and default_episodes >= 1):
        p.add("episodes", f"must be an integer >= 1, got {_shown(default_episodes)}")
        default_episodes = 192
    if not _number(default_allowance) or default_allowance < 0:
        p.add("allowance_mm", f"must be a number >= 0, got {_shown(default_allowance)}")
        default_allowance = 20.0
    claims = data.get("claims", {})
    if not isinstance(claims, dict):
        p.add("claims", f"must be a table (file, scenes), got {_shown(claims)}")
        claims = {}
    for k in claims:
        if k not in _CLAIMS:
            p.add(f"claims.{k}", f"unknown field{suggest(k, _CLAIMS)}")
    for k in _CLAIMS & set(claims):
        if not (isinstance(claims[k], str) and claims[k]):
            p.add(f"claims.{k}", f"must be a name, got {_shown(claims[k])}")
    raw = data.get("experiment")
    if not isinstance(raw, list) or not raw:
        p.add("experiment", "a protocol needs one or more [[experiment]] tables")
        raw = []
    experiments, names = [], set()
    for i, e in enumerate(raw):
        if not isinstance(e, dict):
            p.add(f"experiment[{i}]", "must be a table")
            continue
        name = e.get("name", f"experiment{i}")
        if not isinstance(name, str):
            p.add(f"experiment[{i}].name", f"must be a string, got {_shown(name)}")
            name = f"experiment{i}"
        where = f"experiment[{i}] ({name})"
        kind = e.get("kind")
        if not isinstance(kind, str) or kind not in KINDS:
            shown = _shown(kind)
            p.add(f"{where}.kind", f"unknown kind {shown}{suggest(str(kind), KINDS)}; choose from {', '.join(KINDS)}")
            continue
        allowed = _COMMON | _FIELDS[kind]
        for k in e:
            if k not in allowed:
                p.add(f"{where}.{k}", f"unknown field for kind {kind}{suggest(k, allowed)}")
        for k in sorted(_REQUIRED[kind] | {"workcells"} - set(e)):
            if k not in e:
                p.add(f"{where}.{k}", "missing")
        _check_types(p, where, e)
        if name in names:
            p.add(f"{where}.name", f"two experiments are named {name!r}")
        names.add(name)
        params = {k: v for k, v in e.items() if k not in _COMMON}
        experiments.append(Experiment(
            name=str(name), kind=kind, title=str(e.get("title", "")), workcells=_workcells(e.get("workcells")),
            episodes=e.get("episodes", default_episodes) if isinstance(e.get("episodes", default_episodes), int) else default_episodes,
            allowance_mm=float(e["allowance_mm"]) if _number(e.get("allowance_mm")) else float(default_allowance),
            params=params, policy=e.get("policy"),
        ))
    p.raise_if_any()
    return Protocol(str(data.get("name", Path(source).stem)), str(data.get("description", "")), source, tuple(experiments),
                    str(claims.get("file", "paper")), claims.get("scenes"))


def builtin_protocols() -> list[str]:
    """Return the names of the built-in protocols."""
    return sorted(f.name[:-5] for f in protocols_dir().iterdir() if f.name.endswith(".toml"))


def load_protocol(name_or_path: str) -> Protocol:
    """Return the built-in protocol ``name`` or the protocol file at a path; raise ProtocolError naming the problem."""
    s = str(name_or_path)
    if s in builtin_protocols():
        text, source = (protocols_dir() / f"{s}.toml").read_text(encoding="utf-8"), f"{s} (built-in protocol)"
    else:
        path = Path(s).expanduser()
        if not s or not path.exists():
            hint = suggest(s, builtin_protocols()) or f"; built-in protocols: {', '.join(builtin_protocols())}"
            raise ProtocolError(f"unknown protocol {s!r}: neither a built-in name nor a file{hint}")
        try:
            text = read_text(path)
        except TwotermError as exc:
            raise ProtocolError(str(exc)) from None
        source = str(path)
    return parse_protocol(loads_toml(text, source, ProtocolError), source)


# -- planning --------------------------------------------------------------------------------------------


def _mm(v):
    return None if v is None else float(v) / 1000.0


def _fallback_given(q: dict) -> list:
    """Return the experiment's fallback parameters as given values: ``fallback_params`` and the declared aliases."""
    items = registry.given(q.get("fallback_params"), "fallback_params.")
    table = registry.aliases()
    for k in sorted(set(q) & set(table)):
        fb, p = table[k]
        items.append(registry.Given(k, f"{fb}.{p.name}", q[k]))
    return items


def _plan_one(e: Experiment, s: Settings) -> Plan:
    q = e.params
    fp = _fallback_given(q)
    if e.kind == "reach":
        return reach(s)
    if e.kind == "occupancy":
        return occupancy(s, [_mm(m) for m in q["margins_mm"]])
    if e.kind == "frontier":
        floors = [None if f == "none" else _mm(f) for f in q.get("floors_mm", [])] or [None]
        return frontier(s, q["predicate"], [_mm(m) for m in q["margins_mm"]], floors, q.get("fallback", "retreat"), fp)
    if e.kind == "baselines":
        arms: list[ArmConfig] = []
        for pred, margins in q["margins_mm"].items():
            arms += frontier(s, pred, [_mm(m) for m in margins], [None], q.get("fallback", "retreat"), fp).arms
        return Plan("baselines", _unique(arms), s)
    if e.kind == "fallback":
        return fallback(s, q["predicate"], _mm(q.get("margin_mm")), list(q["fallbacks"]), _mm(q.get("floor_mm")), fp)
    return noise(s, q["predicate"], _mm(q["margin_mm"]), [_mm(x) for x in q.get("terminal_sigma_mm", [])],
                 [_mm(x) for x in q.get("payload_sigma_mm", [])], _mm(q.get("floor_mm")), q.get("fallback", "retreat"), fp)


def _unique(arms: list[ArmConfig]) -> list[ArmConfig]:
    seen: dict[str, ArmConfig] = {}
    for a in arms:
        seen.setdefault(a.config_hash, a)
    return list(seen.values())


def plan_study(protocol: Protocol, base: Settings, episodes: int | None = None) -> StudyPlan:
    """Return the study's plan; ``base`` gives the run-wide settings, ``episodes`` overrides every count.

    Every experiment is planned before anything runs, so a bad value anywhere
    fails first, naming the experiment.
    """
    plans, problems = [], []
    for e in protocol.experiments:
        s = replace(base, workcells=e.workcells, policy=e.policy or base.policy,
                    episodes=episodes if episodes is not None else e.episodes, allowance_m=e.allowance_mm / 1000.0)
        try:
            plans.append((e, _plan_one(e, s)))
        except TwotermError as exc:
            # A workcell file's own list of problems ("wc.toml: 2 problems:" and "  - ..." lines) is flattened:
            # each problem keeps its experiment and its file, so the CLI's one line per problem names both.
            first, _, rest = str(exc).partition("\n")
            items = rest.split("\n") if rest else []
            source, sep, count = first.rpartition(": ")
            if sep and count.endswith(" problems:") and items and all(x.startswith("  - ") for x in items):
                problems += [f"experiment {e.name!r} ({e.kind}): {source}: {x[4:]}" for x in items]
            else:
                problems.append(f"experiment {e.name!r} ({e.kind}): {' '.join(str(exc).split(chr(10)))}")
    if problems:
        head = f"{protocol.source}: " + ("" if len(problems) == 1 else f"{len(problems)} problems:\n  - ")
        raise ProtocolError(head + "\n  - ".join(problems))
    arms: dict[str, ArmConfig] = {}
    seeds: dict[str, range] = {}
    members: dict[str, list[str]] = {}
    for e, plan in plans:
        for a in plan.arms:
            h = a.config_hash
            arms.setdefault(h, a)
            r = plan.settings.seeds
            old = seeds.get(h)
            seeds[h] = r if old is None or len(r) > len(old) else old
            members.setdefault(h, []).append(e.name)
    return StudyPlan(protocol, plans, list(arms.values()), seeds, members, base)


def run_study(store: Store, study: StudyPlan, argv: list[str] = (), progress: Progress | None = None) -> RunResult:
    """Run every (arm, seed) of the study not yet stored, as one run; return it (resumable like any command)."""
    return run_arms(store, "study", list(argv), study.arms, study.settings, progress, seeds=study.seeds)


@dataclass(frozen=True)
class Estimate:
    """A wall-time estimate from a timing sample."""

    seconds: float
    per_arm_episode_s: float
    sample_arm_episodes: int
    sample_seconds: float


def estimate(study: StudyPlan, samples: int | None = None) -> Estimate:
    """Return the study's projected wall time on this machine from running one seed of each trunk group now.

    Every group of arms that shares a trunk (one workcell, policy and step
    cap) runs one seed task, all its arms with prefix sharing as the study
    will run them (nothing is stored); a group's cost per arm-episode times
    its arm-episodes, summed and divided by the workers (about linear on this
    machine: two processes run at twice one), is the projection. Groups take
    different seeds (spread over their range), so one unlucky seed does not
    set the rate for the whole study. ``samples`` limits the sample to that
    many of the largest groups; the rest are projected at their mean rate.
    """
    groups = sorted(group_by_trunk(study.arms), key=len, reverse=True)
    sampled = groups if samples is None else groups[:samples]
    tasks = []
    for i, group in enumerate(sampled):
        pool = sorted(set().union(*(set(study.seeds[a.config_hash]) for a in group)))
        seed = pool[(i * 37) % len(pool)]
        want = {a.config_hash: range(seed, seed + 1) for a in group if seed in study.seeds[a.config_hash]}
        tasks.append((group, plan_tasks([a for a in group if a.config_hash in want], {}, study.settings, want)))
    state = WorkerState()
    core_s, n, dt_all, rates = 0.0, 0, 0.0, []
    for group, ts in tasks:
        t = ts[0]  # build the group's simulator (and load the compiled kernels) outside the timing
        state.run(replace(t, arms=tuple(replace(a, max_steps=2) for a in t.arms[:1])))
        t0 = time.perf_counter()
        k = sum(len(state.run(t)) for t in ts)
        dt = time.perf_counter() - t0
        dt_all += dt
        n += k
        rate = dt / max(k, 1)
        rates.append(rate)
        core_s += rate * sum(len(study.seeds[a.config_hash]) for a in group)
    mean = sum(rates) / max(len(rates), 1)
    for group in groups[len(sampled):]:
        core_s += mean * sum(len(study.seeds[a.config_hash]) for a in group)
    workers = max(1, study.settings.workers)
    per = core_s / max(study.episodes, 1)
    return Estimate(per * study.episodes / workers, per, n, dt_all)
