"""A pilot to plan from: the observed discordance of two stored arms on the seeds they share.

``twoterm power --db DB --arms A,B --difference D`` reads it: of the seeds
both arms ran ok, the share whose outcomes differ, (b + c) / n, is the
discordance rate McNemar's power (:mod:`twoterm_cli.results.stats`) needs, so the
planner starts from what the arms did rather than a guess.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select

from ...arms import ArmConfig
from ...errors import InputError
from ..stats import Paired, paired
from ...store import Arm, Store
from .data import ArmData, load_arms
from .tables import filter_label, mm

#: The outcomes a pilot can be read on: success, or a hazard at the allowance.
OUTCOMES = ("hazard", "success")


@dataclass(frozen=True)
class Pilot:
    """Two stored arms compared on one outcome over the seeds both ran ok."""

    arm_a: int
    arm_b: int
    label_a: str
    label_b: str
    outcome: str  # "hazard" or "success"
    allowance_m: float
    result: Paired  # pairs, b (only A had the outcome), c (only B), rates

    @property
    def discordance(self) -> float:
        """Return (b + c) / n: the share of shared seeds whose outcomes differ."""
        r = self.result
        return (r.b + r.c) / r.pairs

    def describe(self) -> str:
        """Return one line: which arms, which outcome, on how many seeds, b, c, the discordance and the difference seen."""
        r = self.result
        what = f"hazard at {mm(self.allowance_m)} mm" if self.outcome == "hazard" else "success"
        return (f"pilot: arm {self.arm_a} ({self.label_a}) vs arm {self.arm_b} ({self.label_b}), {what}, on {r.pairs} "
                f"shared seeds: b = {r.b}, c = {r.c}, discordance {self.discordance:.3g}, observed difference "
                f"{r.difference:+.3g}")


def _text(i: int, c: ArmConfig) -> str:
    return f"{i} ({c.workcell}, {c.policy}: {c.label()})"


def resolve_arm(store: Store, ref: str) -> tuple[int, ArmConfig]:
    """Return (id, config) of the arm ``ref``: its id, or its label as the report (or ``ArmConfig.label``) prints it.

    A label is matched case-insensitively; one that names several arms (the
    same operating point on two workcells) is refused with their ids.
    """
    ref = str(ref).strip()
    with store.session() as s:
        rows = [(i, ArmConfig.from_json(j)) for i, j in s.execute(select(Arm.id, Arm.config_json).order_by(Arm.id))]
    if ref.isdigit():
        hit = [(i, c) for i, c in rows if i == int(ref)]
    else:
        want = " ".join(ref.lower().split())
        hit = [(i, c) for i, c in rows
               if want in (c.label().lower(), filter_label(ArmData(i, c, {})).lower())]
    if not hit:
        raise InputError(f"no arm {ref!r} in the database (an arm id or label; list them: "
                         "twoterm sql \"SELECT id, workcell, predicate, margin_m, fallback FROM arms\")")
    if len(hit) > 1:
        raise InputError(f"arm label {ref!r} names {len(hit)} arms: " + "; ".join(_text(i, c) for i, c in hit)
                         + "; give the id")
    return hit[0]


def split_arms(store: Store, text: str) -> tuple[str, str]:
    """Return the two arm references of ``--arms A,B``: ids, or labels (which hold commas themselves).

    "A;B" splits at the semicolon; otherwise the split is the one comma at
    which both sides name an arm.
    """
    if ";" in text:
        parts = [x.strip() for x in text.split(";")]
        if len(parts) == 2 and all(parts):
            return parts[0], parts[1]
    else:
        parts = text.split(",")
        if len(parts) == 2 and all(x.strip() for x in parts):
            return parts[0].strip(), parts[1].strip()
        fits = []
        for k in range(1, len(parts)):
            left, right = ",".join(parts[:k]).strip(), ",".join(parts[k:]).strip()
            try:
                resolve_arm(store, left), resolve_arm(store, right)
            except InputError:
                continue
            fits.append((left, right))
        if len(fits) == 1:
            return fits[0]
    raise InputError(f"--arms must name two arms, A,B (ids or labels; A;B where a label's commas make A,B ambiguous), "
                     f"got {text!r}")


def read_pilot(store: Store, ref_a: str, ref_b: str, outcome: str = "hazard", allowance_m: float = 0.020) -> Pilot:
    """Return the pilot of arms ``ref_a`` and ``ref_b`` (ids or labels) on ``outcome``, on every seed both ran ok.

    Raises InputError for an unknown arm, the same arm twice, no shared seed,
    or no discordant pair: with b = c = 0 the arms agreed on every shared
    seed and the pilot gives no discordance rate to plan with.
    """
    if outcome not in OUTCOMES:
        raise InputError(f"the pilot's outcome must be one of {', '.join(OUTCOMES)}, got {outcome!r}")
    (ia, ca), (ib, cb) = resolve_arm(store, ref_a), resolve_arm(store, ref_b)
    if ia == ib:
        raise InputError(f"--arms names arm {ia} twice; a pilot compares two arms")
    arms = {a.id: a for a in load_arms(store, arm_ids=[ia, ib])}
    a, b = arms[ia], arms[ib]
    if outcome == "hazard":
        ya, yb = a.hazard_by_seed(allowance_m), b.hazard_by_seed(allowance_m)
    else:
        ya, yb = a.success_by_seed(), b.success_by_seed()
    r = paired(ya, yb)
    if not r.pairs:
        raise InputError(f"arms {ia} and {ib} share no seed run ok on both ({a.n} and {b.n} ok episodes): there is no "
                         "matched pair to read a discordance from")
    if r.b + r.c == 0:
        raise InputError(f"arms {ia} and {ib} have no discordant pair on {outcome}: they agreed on all {r.pairs} shared "
                         "seeds, so the pilot gives no discordance rate to plan with (a difference shows only on seeds "
                         "where the arms differ); run more seeds, or give --p-discordant")
    return Pilot(ia, ib, filter_label(a), filter_label(b), outcome, allowance_m, r)
