"""The paper's claims checked against stored episodes: each claim's value here, its 95% interval, its test and a verdict.

A claims file (TOML) lists claims. A claim names the arms it compares (by
workcell or workcell condition, policy, predicate, margin, floor, fallback and
its parameters, noise), a statistic, the value the paper reports (a number, or
a [low, high] range) and where in the paper it comes from. Statistics:

- ``rate``: one arm's success or hazard rate (95% Wilson interval);
- ``difference``: the paired difference ``arm - reference`` of the success or
  hazard rate on the seeds both ran (Newcombe's hybrid score interval,
  McNemar's exact test);
- ``intervention_ratio``: the arm's intervention rate over the reference's
  (95% percentile interval of a paired bootstrap over matched episodes,
  2,000 resamples from a generator seeded with 0);
- ``contact_free_share``: the share of the arm's hazard episodes with no step
  within the allowance in contact (Wilson);
- ``no_direction_share``: the share of barrier-projection interventions that
  found no direction and held (Wilson over interventions).

An arm selector that names several workcells (a list, or ``condition``) pools
them: a pair is a (workcell, seed).

Scenes. The claims are read in one scene source: the home-built workcells by
default, or another (``libero``) named by ``scenes`` (``twoterm claims paper
--scenes libero``, a protocol's ``[claims] scenes``). A claims file maps each
workcell its claims name to that scene's counterpart (``[scenes.libero]
workcell = {frontier_bench = "libero_frontier_bench", ...}``) and says why a
workcell has none (``none = {...}``): a claim naming one reads *not run* with
that reason. A selector that names no workcell (a ``condition``, or none)
takes only the arms of the scene source the claims are read in, so one
database holding both studies never pools a home-built bench with a LIBERO
one. The claims, their values and sources are the same in every scene.

Verdicts (docs/report.md states the rule):

- *not run*: an arm the claim names has no episodes here, or the statistic is
  undefined (no hazard episode, no intervention);
- *reproduced*: the 95% interval meets the paper's value (or range), and,
  for a claim marked ``effect = true`` (the paper found the effect
  significant), lies wholly on the paper's side of the claim's null value
  (0 for a difference, 1 for a ratio);
- *same direction*: not reproduced, but the interval lies wholly on the
  paper's side of the null: an effect of the paper's sign and another size;
- *not reproduced*: anything else.

The verdict is a report, never a target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..._resources import protocols_dir, workcells_dir
from ...errors import InputError, TwotermError, suggest
from ...filter.registry import FALLBACKS, PREDICATES, fallback as fallback_entry
from ..stats import paired, wilson
from .analyses import matched_hazard, pooled
from .data import ArmData
from ...workcells.spec import loads_toml, read_text
from .tables import TableData, _condition, mm, one_reference, stored_spec

STATISTICS = ("rate", "difference", "intervention_ratio", "contact_free_share", "no_direction_share")
OUTCOMES = ("success", "hazard")
VERDICTS = ("reproduced", "same direction", "not reproduced", "not run")
_PAIRED = ("difference", "intervention_ratio")
_SELECTOR = {"workcell", "condition", "policy", "predicate", "margin_mm", "floor_mm", "fallback", "fallback_params",
             "noise", "noise_sigma_mm"}
_CLAIM = {"id", "text", "source", "statistic", "outcome", "paper", "null", "effect", "allowance_mm", "arm", "reference"}
_TOP = {"name", "description", "allowance_mm", "claim", "scenes"}
#: The scene sources a claims file can map its workcells to (a workcell file with a ``[libero]`` table is a
#: LIBERO scene); the default, the home-built workcells, is the claims' own and needs no table.
HOME = "home-built"
SCENES = ("libero",)
_SCENE = {"description", "workcell", "none"}
BOOTSTRAP = 2000


class ClaimsError(InputError):
    """A claims file is unreadable or invalid; the message is one line naming the file and the field."""


@dataclass(frozen=True)
class Selector:
    """Which arms one side of a claim takes. Absent fields match anything, except noise (exact geometry) and
    fallback_params (the fallback's defaults for every parameter not given)."""

    workcells: tuple[str, ...] = ()
    condition: str | None = None
    policy: str | None = None
    predicate: str | None = None
    margin_mm: float | str | None = None  # a number, or "matched": the margin whose hazard is closest to the reference's
    floor_mm: float | str | None = None  # a number, or "none": no floor
    fallback: str | None = None
    fallback_params: dict = field(default_factory=dict)
    noise: str = "none"
    noise_sigma_mm: float | None = None
    scene: str | None = None  # with no workcell named: only the arms of this scene source (HOME or a SCENES name)

    def matches(self, a: ArmData) -> bool:
        c = a.config
        if self.workcells and c.workcell not in self.workcells:
            return False
        if not self.workcells and self.scene is not None and scene_of(c) != self.scene:
            return False
        if self.condition is not None and _condition(c) != self.condition:
            return False
        if self.policy is not None and c.policy != self.policy and policy_kind(c.policy) != self.policy:
            return False
        if self.predicate is not None and c.predicate != self.predicate:
            return False
        if isinstance(self.margin_mm, (int, float)) and not _same_mm(c.margin_m, self.margin_mm):
            return False
        if self.floor_mm == "none" and c.floor_m is not None:
            return False
        if isinstance(self.floor_mm, (int, float)) and not _same_mm(c.floor_m, self.floor_mm):
            return False
        if self.fallback is not None and c.fallback != self.fallback:
            return False
        if c.fallback is not None and c.fallback_params:
            want = {**fallback_entry(c.fallback).make().params(), **self.fallback_params}
            if any(c.fallback_params.get(k) != v for k, v in want.items() if k != "name" and k in c.fallback_params):
                return False
        if c.noise_kind != self.noise:
            return False
        return self.noise_sigma_mm is None or _same_mm(c.noise_sigma_m, self.noise_sigma_mm)

    def describe(self) -> str:
        """Return the selector as a short label: "frontier_bench: conjunctive 20 mm, hold"."""
        where = ", ".join(self.workcells) or (f"{self.condition} benches" if self.condition else "every workcell")
        if not self.workcells and self.scene not in (None, HOME):
            where += f" ({self.scene})"
        what = self.predicate or "any predicate"
        if self.margin_mm is not None:
            what += f" {self.margin_mm if isinstance(self.margin_mm, str) else f'{self.margin_mm:g}'}"
            what += "" if self.floor_mm is None else "/none" if self.floor_mm == "none" else f"/{self.floor_mm:g}"
            what += "" if self.margin_mm == "matched" else " mm"
        if self.fallback:
            what += f", {self.fallback}" + "".join(f" {k}={v}" for k, v in sorted(self.fallback_params.items()))
        if self.noise != "none":
            what += f", {self.noise} bias {self.noise_sigma_mm:g} mm"
        return f"{where}: {what}"


@dataclass(frozen=True)
class Claim:
    """One finding of the paper, as a statistic over selected arms with the paper's value."""

    id: str
    text: str
    source: str
    statistic: str
    outcome: str | None
    paper: tuple[float, float]  # low, high (equal for a single value)
    null: float | None
    allowance_m: float
    arm: Selector
    reference: Selector | None = None
    effect: bool = False  # the paper reports the effect as significant: here too it must exclude the null

    @property
    def paper_text(self) -> str:
        lo, hi = self.paper
        return _num(lo, self.statistic) if lo == hi else f"{_num(lo, self.statistic)} to {_num(hi, self.statistic)}"


@dataclass(frozen=True)
class Scene:
    """A claims file's map from the workcells its claims name to one scene source's counterparts."""

    name: str  # a SCENES name
    description: str
    workcell: dict[str, str]  # claim's workcell -> its counterpart in this scene
    none: dict[str, str]  # claim's workcell -> why it has no counterpart here

    def place(self, sel: Selector) -> Selector:
        """Return ``sel`` in this scene: each named workcell replaced by its counterpart; raise _NotRun for one without."""
        if not sel.workcells:
            return replace(sel, scene=self.name)
        for w in sel.workcells:
            if w in self.none:
                raise _NotRun(f"{w} has no {self.name} counterpart: {self.none[w]}")
            if w not in self.workcell:
                raise _NotRun(f"{w} has no {self.name} counterpart (not in the claims file's scenes.{self.name})")
        return replace(sel, workcells=tuple(self.workcell[w] for w in sel.workcells), scene=self.name)


@dataclass(frozen=True)
class ClaimSet:
    """A validated claims file: its name, description, where it came from, its claims in order, and its scenes."""

    name: str
    description: str
    source: str
    claims: tuple[Claim, ...]
    scenes: dict[str, Scene] = field(default_factory=dict)

    def scene(self, name: str | None) -> Scene | None:
        """Return the scene ``name`` (None for the home-built default); raise ClaimsError for one the file lacks."""
        if name is None or name == HOME:
            return None
        if name not in self.scenes:
            have = [HOME, *self.scenes]
            raise ClaimsError(f"{self.source}: scenes.{name}: no such scene table{suggest(name, have)}; it has {', '.join(have)}")
        return self.scenes[name]


@dataclass(frozen=True)
class ClaimResult:
    """A claim evaluated on one policy's arms."""

    claim: Claim
    policy: str
    verdict: str
    value: float | None = None
    interval: tuple[float, float] | None = None
    test: str = ""  # the test and its counts, or why the claim was not run


def scene_of(c) -> str:
    """Return the scene source of an arm's workcell: 'libero' for a LIBERO task's scene, else HOME."""
    if c.workcell_spec:  # the stored content has a "libero" table exactly for a LIBERO scene (WorkcellSpec.to_data)
        return "libero" if c.workcell_spec.get("libero") is not None else HOME
    return _source(stored_spec(c))  # an arm stored before its content was kept: the built-in of its name


def arms_scene(arms, claims: ClaimSet) -> str | None:
    """Return the scene source to read ``claims`` in when none is asked for: the arms' own, where every arm is on
    one source's workcells and the claims map to it (a paper-libero database); else None, the home-built default."""
    got = {scene_of(a.config) for a in arms}
    only = got.pop() if len(got) == 1 else None
    return only if only in claims.scenes else None  # HOME is never a scenes table


def _source(spec) -> str:
    return "libero" if spec is not None and spec.libero is not None else HOME


def policy_kind(policy: str) -> str:
    """Return the policy group the claims table reports separately: 'scripted' (scripted, scripted_arc), 'bc', 'openvla'."""
    return "scripted" if policy.startswith("scripted") else policy.split(":", 1)[0]


def _same_mm(x_m: float | None, want_mm: float) -> bool:
    return x_m is not None and abs(x_m * 1000 - float(want_mm)) < 1e-6


def _num(x: float, statistic: str) -> str:
    return f"{x:.2f}" if statistic == "intervention_ratio" else f"{x:+.3f}" if statistic == "difference" else f"{x:.3f}"


# -- loading ----------------------------------------------------------------------------------------------------


def _finite(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _selector(data: Any, where: str, fail) -> Selector:
    if not isinstance(data, dict):
        fail(where, "must be a table of arm fields")
    for k in data:
        if k not in _SELECTOR:
            fail(f"{where}.{k}", f"unknown field{suggest(k, _SELECTOR)}")
    wc = data.get("workcell")
    if wc is not None and not (isinstance(wc, str) and wc or isinstance(wc, list) and wc and all(isinstance(w, str) and w for w in wc)):
        fail(f"{where}.workcell", f"must be a workcell name or a list of names, got {wc!r}")
    for k in ("condition", "policy"):
        if k in data and not (isinstance(data[k], str) and data[k]):
            fail(f"{where}.{k}", f"must be a name, got {data[k]!r}")
    pred = data.get("predicate")
    if pred is not None and pred != "none" and pred not in PREDICATES:
        fail(f"{where}.predicate", f"unknown predicate {pred!r}{suggest(str(pred), PREDICATES)}; stored names: none, {', '.join(PREDICATES)}")
    fb = data.get("fallback")
    if fb is not None and fb not in FALLBACKS:
        fail(f"{where}.fallback", f"unknown fallback {fb!r}{suggest(str(fb), FALLBACKS)}; stored names: {', '.join(FALLBACKS)}")
    params = data.get("fallback_params", {})
    if not isinstance(params, dict):
        fail(f"{where}.fallback_params", "must be a table")
    if params:
        if fb is None:
            fail(f"{where}.fallback_params", "needs a fallback")
        known = {k for k in fallback_entry(fb).make().params() if k != "name"}
        for k in params:
            if k not in known:
                fail(f"{where}.fallback_params.{k}", f"{fb} has no parameter {k!r}{suggest(k, known)}")
    m = data.get("margin_mm")
    if m is not None and not (_finite(m) and m > 0 or m == "matched"):
        fail(f"{where}.margin_mm", f"must be a margin in mm or \"matched\", got {m!r}")
    f = data.get("floor_mm")
    if f is not None and not (_finite(f) and f >= 0 or f == "none"):
        fail(f"{where}.floor_mm", f"must be a floor in mm or \"none\", got {f!r}")
    noise = data.get("noise", "none")
    if noise not in ("none", "terminal", "payload"):
        fail(f"{where}.noise", f"must be none, terminal or payload, got {noise!r}")
    sig = data.get("noise_sigma_mm")
    if sig is not None and not (_finite(sig) and sig >= 0):
        fail(f"{where}.noise_sigma_mm", f"must be a number >= 0, got {sig!r}")
    return Selector(tuple([wc] if isinstance(wc, str) else wc or ()), data.get("condition"), data.get("policy"), pred, m, f,
                    fb, dict(params), noise, sig)


def parse_claims(data: dict, source: str) -> ClaimSet:
    """Return the validated claims of a parsed TOML document; raise ClaimsError at the first problem, naming the field."""
    def fail(where: str, msg: str):
        raise ClaimsError(f"{source}: {where}: {msg}")

    for k in data:
        if k not in _TOP:
            fail(k, f"unknown field{suggest(k, _TOP)}")
    allowance = data.get("allowance_mm", 20)
    if not (_finite(allowance) and allowance >= 0):
        fail("allowance_mm", f"must be a number >= 0, got {allowance!r}")
    raw = data.get("claim")
    if not isinstance(raw, list) or not raw:
        fail("claim", "a claims file needs one or more [[claim]] tables")
    claims, ids = [], set()
    for i, c in enumerate(raw):
        if not isinstance(c, dict):
            fail(f"claim[{i}]", "must be a table")
        where = f"claim[{i}] ({c.get('id', '?')})"
        for k in c:
            if k not in _CLAIM:
                fail(f"{where}.{k}", f"unknown field{suggest(k, _CLAIM)}")
        for k in ("id", "text", "source", "statistic", "paper", "arm"):
            if k not in c:
                fail(f"{where}.{k}", "missing")
        for k in ("id", "text", "source"):
            if not (isinstance(c[k], str) and c[k].strip()):
                fail(f"{where}.{k}", f"must be a non-empty string, got {c[k]!r}")
        if c["id"] in ids:
            fail(f"{where}.id", f"two claims have the id {c['id']!r}")
        ids.add(c["id"])
        stat = c["statistic"]
        if stat not in STATISTICS:
            fail(f"{where}.statistic", f"unknown statistic {stat!r}{suggest(str(stat), STATISTICS)}; choose from {', '.join(STATISTICS)}")
        outcome = c.get("outcome")
        if stat in ("rate", "difference"):
            if outcome not in OUTCOMES:
                fail(f"{where}.outcome", f"{stat} needs outcome = success or hazard, got {outcome!r}")
        elif outcome is not None:
            fail(f"{where}.outcome", f"{stat} takes no outcome")
        if stat in _PAIRED and "reference" not in c:
            fail(f"{where}.reference", f"{stat} compares the arm with a reference: missing")
        if stat not in _PAIRED and "reference" in c:
            fail(f"{where}.reference", f"{stat} is a statistic of one arm: it takes no reference")
        p = c["paper"]
        if _finite(p):
            paper = (float(p), float(p))
        elif isinstance(p, list) and len(p) == 2 and all(_finite(x) for x in p) and p[0] <= p[1]:
            paper = (float(p[0]), float(p[1]))
        else:
            fail(f"{where}.paper", f"must be a number or a [low, high] range, got {p!r}")
        null = c.get("null", 0.0 if stat == "difference" else 1.0 if stat == "intervention_ratio" else None)
        if null is not None and not _finite(null):
            fail(f"{where}.null", f"must be a number, got {null!r}")
        effect = c.get("effect", False)
        if not isinstance(effect, bool):
            fail(f"{where}.effect", f"must be true or false, got {effect!r}")
        if effect and (null is None or paper[0] <= null <= paper[1]):
            fail(f"{where}.effect", "an effect needs a null value and a paper value off it")
        a_mm = c.get("allowance_mm", allowance)
        if not (_finite(a_mm) and a_mm >= 0):
            fail(f"{where}.allowance_mm", f"must be a number >= 0, got {a_mm!r}")
        arm = _selector(c["arm"], f"{where}.arm", fail)
        ref = _selector(c["reference"], f"{where}.reference", fail) if "reference" in c else None
        if ref is not None and ref.margin_mm == "matched":
            fail(f"{where}.reference.margin_mm", "\"matched\" is for the arm: it takes the margin matching the reference's hazard")
        if arm.margin_mm == "matched" and ref is None:
            fail(f"{where}.arm.margin_mm", "\"matched\" needs a reference whose hazard the margin matches")
        claims.append(Claim(c["id"], c["text"].strip(), c["source"].strip(), stat, outcome, paper,
                            None if null is None else float(null), float(a_mm) / 1000.0, arm, ref, effect))
    scenes = _scenes(data["scenes"], fail) if "scenes" in data else {}
    return ClaimSet(str(data.get("name", Path(source).stem)), str(data.get("description", "")), source, tuple(claims), scenes)


def _builtin_spec(name: str):
    """Return the built-in workcell ``name``'s condition and LIBERO table (None: home-built), or None for a name
    that is not built in (a workcell file's).

    Read from the TOML, not loaded: loading a LIBERO workcell needs the ``libero`` extra, and every report reads
    the built-in claims file, so a plain install must be able to check its map.
    """
    import tomllib
    from types import SimpleNamespace

    from ...workcells.spec import builtin_names

    if name not in builtin_names():
        return None
    data = tomllib.loads((workcells_dir() / f"{name}.toml").read_text(encoding="utf-8"))
    return SimpleNamespace(condition=data.get("condition"), libero=data.get("libero"))


def _scenes(data: Any, fail) -> dict[str, Scene]:
    """Return a claims file's validated ``[scenes.NAME]`` tables.

    A map between two built-in workcells is checked: the claim's side is home-built, the counterpart is of the
    scene's source and of the same condition (a frontier bench for a frontier bench). A name that is not built in
    (a workcell file's) is taken as written.
    """
    if not isinstance(data, dict) or not data:
        fail("scenes", "must be a table of [scenes.NAME] tables")
    out = {}
    for name, t in data.items():
        where = f"scenes.{name}"
        if name not in SCENES:
            fail(where, f"unknown scene source{suggest(name, SCENES)}; a claims file maps its workcells to: {', '.join(SCENES)} "
                        f"(the {HOME} workcells are the claims' own)")
        if not isinstance(t, dict):
            fail(where, "must be a table")
        for k in t:
            if k not in _SCENE:
                fail(f"{where}.{k}", f"unknown field{suggest(k, _SCENE)}")
        if not isinstance(t.get("description", ""), str):
            fail(f"{where}.description", f"must be a string, got {t['description']!r}")
        maps = {}
        for k in ("workcell", "none"):
            m = t.get(k, {})
            if not isinstance(m, dict):
                fail(f"{where}.{k}", "must be a table of workcell names")
            for w, v in m.items():
                if not (isinstance(v, str) and v.strip()):
                    fail(f"{where}.{k}.{w}", f"must be {'a workcell name' if k == 'workcell' else 'the reason, a non-empty string'}, got {v!r}")
            maps[k] = dict(m)
        for w in maps["none"]:
            if w in maps["workcell"]:
                fail(f"{where}.none.{w}", f"also mapped in {where}.workcell")
        for w, v in maps["workcell"].items():
            here, there = _builtin_spec(w), _builtin_spec(v)
            if _source(here) != HOME:
                fail(f"{where}.workcell.{w}", f"{w} is a LIBERO workcell: a claim names the {HOME} one")
            if there is not None and _source(there) != name:
                fail(f"{where}.workcell.{w}", f"{v} is not a {name} workcell")
            if here is not None and there is not None and here.condition != there.condition:
                fail(f"{where}.workcell.{w}", f"{w} is a {here.condition} workcell and {v} a {there.condition} one")
        out[name] = Scene(name, t.get("description", "").strip(), maps["workcell"], maps["none"])
    return out


def builtin_claims() -> list[str]:
    """Return the names of the built-in claims files (protocols/claims_<name>.toml)."""
    return sorted(f.name[len("claims_"):-5] for f in protocols_dir().iterdir()
                  if f.name.startswith("claims_") and f.name.endswith(".toml"))


def load_claims(name_or_path: str) -> ClaimSet:
    """Return the built-in claims ``name`` or the claims file at a path; raise ClaimsError naming the problem."""
    s = str(name_or_path)
    if s in builtin_claims():
        path, source = protocols_dir() / f"claims_{s}.toml", f"{s} (built-in claims)"
    else:
        path, source = Path(s).expanduser(), s
        if not s or not path.is_file():
            raise ClaimsError(f"{s}: neither a built-in claims name ({', '.join(builtin_claims())}) nor a file"
                              + suggest(s, builtin_claims()))
    try:
        text = read_text(path)
    except TwotermError as exc:  # unreadable, or not text
        raise ClaimsError(f"{source}: {exc}") from None
    # The parse workcell and study files go through: invalid TOML, and nesting too deep, are one line.
    return parse_claims(loads_toml(text, source, ClaimsError), source)


def protocol_claims(file: str, scenes: str | None, protocol: str) -> ClaimSet:
    """Return the claims a protocol ends with (its ``[claims] file``), checked to have its ``scenes`` table;
    a problem is one ClaimsError line naming the protocol and the field."""
    try:
        cs = load_claims(file)
        cs.scene(scenes)
    except ClaimsError as exc:
        raise ClaimsError(f"{protocol}: claims: {exc}") from None
    return cs


# -- evaluation -------------------------------------------------------------------------------------------------


class _NotRun(Exception):
    """The claim cannot be evaluated on these arms; the message says why."""


def _side(sel: Selector, arms: list[ArmData], policy: str) -> dict[str, list[ArmData]]:
    """Return the arms a selector takes for one policy group, by workcell."""
    out: dict[str, list[ArmData]] = {}
    for a in arms:
        if a.n and policy_kind(a.config.policy) == policy and sel.matches(a):
            out.setdefault(a.config.workcell, []).append(a)
    return out


def _one(by_wc: dict[str, list[ArmData]], sel: Selector) -> dict[str, ArmData]:
    for wc, v in by_wc.items():
        if len(v) > 1:
            raise _NotRun(f"{len(v)} arms match {sel.describe()} on {wc} (arm ids {', '.join(str(a.id) for a in v)}): "
                          "the claim must name one")
    return {wc: v[0] for wc, v in by_wc.items()}


def _require(by_wc: dict, sel: Selector) -> None:
    if not by_wc:
        raise _NotRun(f"no episodes of {sel.describe()}")


def _outcome(a: ArmData, outcome: str, allowance_m: float) -> dict:
    return a.success_by_seed() if outcome == "success" else a.hazard_by_seed(allowance_m)


def _pair_arms(claim: Claim, arms: list[ArmData], policy: str) -> tuple[ArmData, ArmData]:
    """Return the reference and arm sides pooled over the workcells both have, restricted to the seeds both ran."""
    ref_by = _side(claim.reference, arms, policy)
    _require(ref_by, claim.reference)
    ref = _one(ref_by, claim.reference)
    arm_by = _side(claim.arm, arms, policy)
    _require(arm_by, claim.arm)
    if claim.arm.margin_mm == "matched":
        # Per margin, pooled over the workcells the reference has; the margin whose hazard is closest to the reference's.
        wcs = sorted(set(ref) & set(arm_by))
        by_margin: dict[float, list[ArmData]] = {}
        for wc in wcs:
            for a in arm_by[wc]:
                by_margin.setdefault(a.config.margin_m, []).append(a)
        cands = [pooled(v) for m, v in sorted(by_margin.items(), key=lambda kv: kv[0] or 0) if len(v) == len(wcs)]
        if not cands:
            raise _NotRun(f"no margin of {claim.arm.describe()} ran on every workcell of the reference")
        ref_pool = pooled([ref[w] for w in wcs])
        best = matched_hazard(cands, ref_pool.hazard_rate(claim.allowance_m), claim.allowance_m)
        arm = {w: next(a for a in arm_by[w] if a.config.margin_m == best.config.margin_m) for w in wcs}
    else:
        arm = _one(arm_by, claim.arm)
    wcs = sorted(set(ref) & set(arm))
    if not wcs:
        raise _NotRun(f"{claim.reference.describe()} and {claim.arm.describe()} share no workcell")
    rs, as_ = [], []
    for w in wcs:
        seeds = set(ref[w].episodes) & set(arm[w].episodes)
        rs.append(ref[w].restrict(seeds))
        as_.append(arm[w].restrict(seeds))
    r, a = pooled(rs), pooled(as_)
    if not r.n:
        raise _NotRun("the arms share no seed")
    return r, a


def _bootstrap_ratio(r: ArmData, a: ArmData) -> tuple[float, tuple[float, float]]:
    import numpy as np

    seeds = sorted(set(r.episodes) & set(a.episodes))
    x = np.array([[r.episodes[s].interventions, r.episodes[s].steps, a.episodes[s].interventions, a.episodes[s].steps]
                  for s in seeds], dtype=float)
    if x[:, 0].sum() == 0 or x[:, 1].sum() == 0 or x[:, 3].sum() == 0:
        raise _NotRun("the reference never intervened: the ratio is undefined")
    value = (x[:, 2].sum() / x[:, 3].sum()) / (x[:, 0].sum() / x[:, 1].sum())
    rng = np.random.default_rng(0)  # a fixed seed: the same database gives the same interval
    idx = rng.integers(0, len(seeds), size=(BOOTSTRAP, len(seeds)))
    s = x[idx].sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = (s[:, 2] / s[:, 3]) / (s[:, 0] / s[:, 1])
    ratios = ratios[np.isfinite(ratios)]
    return float(value), (float(np.percentile(ratios, 2.5)), float(np.percentile(ratios, 97.5)))


def _single(claim: Claim, arms: list[ArmData], policy: str) -> list[ArmData]:
    by = _side(claim.arm, arms, policy)
    _require(by, claim.arm)
    return [a for v in by.values() for a in v]


def _statistic(claim: Claim, arms: list[ArmData], policy: str) -> tuple[float, tuple[float, float], str]:
    """Return the claim's value here, its 95% interval and its test; raise _NotRun when it cannot be computed."""
    eps = claim.allowance_m
    if claim.statistic in _PAIRED:
        r, a = _pair_arms(claim, arms, policy)
        if claim.statistic == "intervention_ratio":
            value, ci = _bootstrap_ratio(r, a)
            return value, ci, (f"interventions {a.interventions()}/{a.total_steps()} vs {r.interventions()}/{r.total_steps()} "
                               f"steps; paired bootstrap, n = {r.n}")
        res = paired(_outcome(r, claim.outcome, eps), _outcome(a, claim.outcome, eps))
        m = "" if claim.arm.margin_mm != "matched" else f"; matched margin {mm(a.config.margin_m)} mm"
        return res.difference, res.interval(), f"McNemar p = {_p(res.p)} (b/c {res.b}/{res.c}), n = {res.pairs}{m}"
    sel = _single(claim, arms, policy)
    if claim.statistic == "rate":
        if len({a.config.workcell for a in sel}) < len(sel):
            _one(_side(claim.arm, arms, policy), claim.arm)  # raises: several arms on one workcell
        a = pooled(sel) if len(sel) > 1 else sel[0]
        k = sum(_outcome(a, claim.outcome, eps).values())
        return k / a.n, wilson(k, a.n), f"{k}/{a.n} episodes, Wilson"
    if claim.statistic == "contact_free_share":
        hz = [e for a in sel for e in a.episodes.values() if e.hazard(eps)]
        if not hz:
            raise _NotRun(f"no hazard episode at {mm(eps)} mm")
        k = sum(e.contact_free_hazard(eps) for e in hz)
        return k / len(hz), wilson(k, len(hz)), f"{k}/{len(hz)} hazard episodes without contact, Wilson"
    bar = [a for a in sel if a.config.fallback == "barrier_projection"]
    k, n = sum(a.no_direction_steps() for a in bar), sum(a.interventions() for a in bar)
    if not n:
        raise _NotRun("no barrier-projection intervention")
    return k / n, wilson(k, n), f"{k}/{n} interventions over {len(bar)} arm(s), Wilson"


def _p(p: float) -> str:
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def verdict(paper: tuple[float, float], interval: tuple[float, float], null: float | None, effect: bool = False) -> str:
    """Return the verdict of a value with its 95% interval against the paper's value or range (docs/report.md).

    Same side: the interval lies wholly on the side of ``null`` where the
    paper's value lies. A claimed ``effect`` (the paper found it significant)
    is reproduced only when the interval meets the paper's value and is on
    its side; any other claim when the interval meets the paper's value.
    """
    lo, hi = interval
    meets = lo <= paper[1] and paper[0] <= hi
    side = null is not None and ((paper[0] > null and lo > null) or (paper[1] < null and hi < null))
    if meets and (side or not effect):
        return "reproduced"
    if side:
        return "same direction"
    return "not reproduced"


def policies(arms: list[ArmData]) -> list[str]:
    """Return the policy groups the stored arms have, scripted first."""
    kinds = {policy_kind(a.config.policy) for a in arms if a.n}
    return sorted(kinds, key=lambda k: (k != "scripted", k))


def placed(claim: Claim, scene: Scene | None) -> Claim:
    """Return ``claim`` read in ``scene`` (None: the home-built workcells); raise _NotRun for a workcell with no counterpart."""
    if scene is None:
        put = lambda sel: sel if sel.workcells else replace(sel, scene=HOME)
    else:
        put = scene.place
    return replace(claim, arm=put(claim.arm), reference=None if claim.reference is None else put(claim.reference))


def evaluate(claims: ClaimSet, arms: list[ArmData], policy: str | None = None, scenes: str | None = None) -> list[ClaimResult]:
    """Return every claim evaluated for each policy group (or only ``policy``), claim by claim, in the scene
    source ``scenes`` (a name the claims file maps to; None: the home-built workcells)."""
    scene = claims.scene(scenes)
    out = []
    arms = one_reference(arms)  # an occupancy-counting unfiltered arm duplicates the plain one: the same episodes
    for pol in ([policy] if policy else policies(arms)):
        for c in claims.claims:
            if c.arm.policy is not None and policy_kind(c.arm.policy) != pol:
                continue
            try:
                value, ci, test = _statistic(placed(c, scene), arms, pol)
            except _NotRun as exc:
                out.append(ClaimResult(c, pol, "not run", test=str(exc)))
                continue
            out.append(ClaimResult(c, pol, verdict(c.paper, ci, c.null, c.effect), value, ci, test))
    return out


def claims_tables(results: list[ClaimResult], claims: ClaimSet, scenes: str | None = None) -> list[TableData]:
    """Return one claims table per policy group (``scenes``: the scene source ``results`` were evaluated in)."""
    scene = claims.scene(scenes)
    by: dict[str, list[ClaimResult]] = {}
    for r in results:
        by.setdefault(r.policy, []).append(r)
    out = []
    for pol, rs in by.items():
        rows, vals, recs = [], [], []
        for r in rs:
            c = r.claim
            here = "--" if r.value is None else f"{_num(r.value, c.statistic)} [{_num(r.interval[0], c.statistic)}, " \
                                                 f"{_num(r.interval[1], c.statistic)}]"
            rows.append([c.id, c.text, c.paper_text, c.source, here, r.test, r.verdict])
            vals.append({"id": c.id, "verdict": r.verdict, "value": r.value, "interval": r.interval, "paper": c.paper})
            recs.append({"policy": pol, "id": c.id, "statistic": c.statistic, "outcome": c.outcome,
                         "allowance_mm": round(c.allowance_m * 1000, 6), "paper_lo": c.paper[0], "paper_hi": c.paper[1],
                         "value": r.value, "lo": r.interval[0] if r.interval else None,
                         "hi": r.interval[1] if r.interval else None, "null": c.null, "verdict": r.verdict, "test": r.test,
                         "source": c.source, **({} if scene is None else {"scenes": scene.name})})
        counts = {v: sum(r.verdict == v for r in rs) for v in VERDICTS}
        notes = [f"policy: {pol}", f"claims: {claims.source}; " + ", ".join(f"{n} {v}" for v, n in counts.items()),
                 "here: this database's value with its 95% interval (differences: arm minus reference on matched seeds, "
                 "Newcombe's hybrid score interval; rates and shares: Wilson; intervention ratios: paired bootstrap)",
                 "verdict: reproduced when the interval meets the paper's value or range (and, for an effect the paper "
                 "found significant, lies wholly on its side of the null: 0 for a difference, 1 for a ratio); same "
                 "direction when it lies wholly on the paper's side of the null but misses its value; not run when an arm "
                 "is missing or the statistic is undefined; else not reproduced",
                 "the verdicts report; nothing in the simulation or the policies is tuned to move them"]
        if scene is not None:
            used = dict.fromkeys(w for r in rs for sel in (r.claim.arm, r.claim.reference) if sel for w in sel.workcells)
            notes[2:2] = [f"scenes: {scene.name} (the claims file's scenes.{scene.name}): each workcell a claim names is read "
                          f"as its {scene.name} counterpart, a selector naming none (a condition) takes only {scene.name} "
                          "arms; the paper's values and sources are unchanged",
                          "counterparts: " + ", ".join(f"{w} -> {scene.workcell[w]}" for w in used if w in scene.workcell)
                          + "".join(f"; {w}: none ({scene.none[w]})" for w in used if w in scene.none)]
        what = f"{pol} policies" + ("" if scene is None else f", {scene.name} scenes")
        out.append(TableData(f"claims_{pol}", f"The paper's claims checked on this database ({what})",
                             ["Claim", "Finding", "Paper", "Where", "Here [95% CI]", "Test", "Verdict"], rows, notes, vals, recs))
    return out


def claims_report(arms: list[ArmData], claims: ClaimSet | str = "paper", scenes: str | None = None) -> list[TableData]:
    """Return the claims tables of ``claims`` (a ClaimSet, or a built-in name or file) on ``arms``, read in the
    scene source ``scenes`` (None: the home-built workcells)."""
    cs = load_claims(claims) if isinstance(claims, str) else claims
    return claims_tables(evaluate(cs, arms, scenes=scenes), cs, scenes)


__all__ = ["Claim", "ClaimResult", "ClaimSet", "ClaimsError", "HOME", "SCENES", "Scene", "Selector", "STATISTICS", "VERDICTS", "builtin_claims",
           "claims_report", "claims_tables", "evaluate", "load_claims", "parse_claims", "placed", "protocol_claims", "policy_kind", "scene_of", "verdict"]
