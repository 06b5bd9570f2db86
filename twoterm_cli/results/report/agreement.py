"""Do two results databases agree? Arms matched by identity, episodes compared column by column, outcomes tested.

``twoterm compare DB_A DB_B`` is this module. Arms are matched by their
stored identity hash (``arms.config_hash``: everything that changes an
episode; provenance lives in ``runs`` and is not part of it). For each arm in
both, on the seeds both hold:

- an episode is *identical* when its ``episodes`` row, every ``steps`` row,
  every ``step_clearances`` row and every ``predicate_activations`` row are
  equal in every column but the bookkeeping ones (:data:`BOOKKEEPING`:
  row ids, run ids, wall-clock time and the inherited-step count, which
  says how an episode was scheduled, not what happened in it);
- the outcomes are compared on the seeds stored ``ok`` in both: success,
  and hazard at the allowance (tightest simultaneous clearance <= allowance),
  each with McNemar's exact test on the discordant pairs;
- the verdict: *identical* (every common episode identical), *numerically
  different, same outcomes* (no discordant pair), *outcomes differ* (some
  Holm-adjusted p < :data:`ALPHA`) or *outcomes differ within chance*.
  The Holm-Bonferroni correction runs over all 2 x (matched arms) tests
  (success and hazard per arm), so the family-wise error rate is ALPHA.

Nothing is written to either database, and step rows are streamed one
episode at a time (one query per arm and table, ordered by seed), so a
database of any size is compared in constant memory.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import asdict, dataclass
from typing import Iterable, Iterator

from sqlalchemy import Connection, Engine, text

from ...arms import ArmConfig
from ...errors import InputError, StoreError
from ..stats import mcnemar_exact
from .tables import arm_label
from ...store.engine import database_url, display_url, head_revision, open_engine, probe, wrap_db_errors
from ...store.models import Episode, PredicateActivation, Step, StepClearance
from ...store.provenance import by_build
from ...store.provenance import stored as stored_provenance

#: Family-wise significance level of the outcome tests.
ALPHA = 0.05
#: Default hazard allowance (m), as the report's.
DEFAULT_ALLOWANCE_M = 0.020
VERDICTS = ("identical", "numerically different, same outcomes", "outcomes differ within chance", "outcomes differ")
#: A matched arm whose two sides share no seed: nothing to compare.
NO_COMMON_SEEDS = "no common seeds"
#: Columns that record how and when a row was stored, not what happened: left out of "identical".
BOOKKEEPING = frozenset({"id", "arm_id", "run_id", "episode_id", "wall_s", "inherited_steps"})


class SchemaMismatch(StoreError):
    """The two databases are at different schema revisions."""


class NoCommonArms(InputError):
    """No arm (after the filters) is in both databases."""


def _columns(model) -> list[str]:
    return [c.name for c in model.__table__.columns if c.name not in BOOKKEEPING]


#: The compared columns of each table, the episode's seed first; the rest ordered by the table's key.
_EPISODE_COLS = [c for c in _columns(Episode) if c != "seed"]
_TABLES = (
    ("steps", _columns(Step), ("t",)),
    ("step_clearances", _columns(StepClearance), ("t", "module", "terminal")),
    ("predicate_activations", _columns(PredicateActivation), ("predicate", "margin_m")),
)


@dataclass(frozen=True)
class ArmAgreement:
    """One arm in both databases, compared on the seeds both hold."""

    config_hash: str
    workcell: str
    policy: str
    label: str
    arm_a: int
    arm_b: int
    seeds_a: int  # episodes stored (any status) in A
    seeds_b: int
    common: int  # seeds in both
    identical: int  # of the common episodes, identical in every compared column
    outcome_pairs: int  # common seeds stored ok in both: the pairs the tests use
    success_b: int  # success in A, not in B
    success_c: int  # success in B, not in A
    p_success: float  # McNemar exact, unadjusted
    hazard_b: int  # hazard in A, not in B
    hazard_c: int
    p_hazard: float
    max_tightest_diff_m: float | None  # largest |tightest clearance A - B| over the common ok seeds
    columns_differ: tuple[str, ...]  # table.column names that differ in some common episode
    p_success_holm: float = 1.0
    p_hazard_holm: float = 1.0
    verdict: str = ""


@dataclass(frozen=True)
class LoneArm:
    """An arm in only one of the databases."""

    db: str  # "A" or "B"
    arm: int
    config_hash: str
    workcell: str
    policy: str
    label: str
    episodes: int


@dataclass(frozen=True)
class Agreement:
    """The comparison of two databases."""

    a: str  # masked URLs
    b: str
    allowance_m: float
    arms: tuple[ArmAgreement, ...]
    only: tuple[LoneArm, ...]
    provenance_a: tuple = ()  # (Provenance, run ids) per build, as db info lists them
    provenance_b: tuple = ()
    test: str = ""
    #: Step-level tables one database stores no row of at all (a slim copy, `twoterm db slim`): not compared.
    not_compared: tuple[str, ...] = ()

    @property
    def identical(self) -> bool:
        """Return whether every matched arm is identical on its common seeds."""
        return all(x.verdict == "identical" for x in self.arms)

    def counts(self) -> dict[str, int]:
        """Return how many matched arms got each verdict."""
        out = {v: 0 for v in (*VERDICTS, NO_COMMON_SEEDS)}
        for x in self.arms:
            out[x.verdict] += 1
        return {k: v for k, v in out.items() if v or k in VERDICTS}


TEST = (f"exact McNemar test per matched arm on success and on hazard at the allowance (seeds ok in both), "
        f"Holm-Bonferroni-adjusted over all 2 x (matched arms) tests, family-wise alpha {ALPHA:g}")


def compare_databases(db_a: str | os.PathLike, db_b: str | os.PathLike, allowance_m: float = DEFAULT_ALLOWANCE_M,
                      workcell: str | None = None, arms: Iterable[str] = ()) -> Agreement:
    """Return how the databases ``db_a`` and ``db_b`` (paths or URLs) agree, reading both without writing.

    ``workcell`` keeps the arms on that workcell; ``arms`` (tokens) keeps the
    arms named by an arm id of DB_A, a config-hash prefix of 6+ hex digits,
    or a predicate or fallback name ('none': the unfiltered arm). Raises
    StoreError subclasses for a database that cannot be compared
    (:class:`SchemaMismatch` for different revisions) and
    :class:`NoCommonArms` when no selected arm is in both.
    """
    if not math.isfinite(allowance_m) or allowance_m < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance_m * 1000:g}")
    tokens = tuple(arms)
    ea, eb = _open_pair(db_a, db_b)
    try:
        names = f"{display_url(database_url(db_a))} or {display_url(database_url(db_b))}"
        with wrap_db_errors(names), ea.connect() as ca, eb.connect() as cb:
            arms_a, arms_b = _arms(ca), _arms(cb)
            keep_a = _select(arms_a, workcell, tokens, ids=True)
            keep_b = _select(arms_b, workcell, tokens, ids=False, id_hashes={arms_a[i]["hash"] for i in arms_a if str(i) in tokens})
            by_hash_a = {arms_a[i]["hash"]: i for i in keep_a}
            by_hash_b = {arms_b[i]["hash"]: i for i in keep_b}
            both = [h for h in by_hash_a if h in by_hash_b]
            only = [_lone("A", arms_a[by_hash_a[h]]) for h in by_hash_a if h not in by_hash_b]
            only += [_lone("B", arms_b[by_hash_b[h]]) for h in by_hash_b if h not in by_hash_a]
            if not both:
                what = "" if not (workcell or tokens) else " after --workcell/--arm"
                raise NoCommonArms(f"no arm is in both databases{what} (A: {len(keep_a)} arms, B: {len(keep_b)}); "
                                   "arms match by their whole identity (workcell content, policy, step cap, filter, "
                                   "simulation version)")
            # A slim copy (`twoterm db slim`) stores no step-level row at all: those tables are compared only
            # where both sides have them, and the comparison says which were left out.
            lacking = {t: [n for n, c in (("A", ca), ("B", cb)) if not _has_rows(c, t)] for t, _, _ in _TABLES}
            tables = tuple(x for x in _TABLES if len(lacking[x[0]]) != 1)
            skipped = tuple(f"{t} (none stored in {side[0]})" for t, side in lacking.items() if len(side) == 1)
            results = [_compare_arm(ca, cb, arms_a[by_hash_a[h]], arms_b[by_hash_b[h]], allowance_m, tables)
                       for h in both]
            prov_a, prov_b = tuple(by_build(stored_provenance(ca))), tuple(by_build(stored_provenance(cb)))
    finally:
        ea.dispose()
        eb.dispose()
    return Agreement(display_url(database_url(db_a)), display_url(database_url(db_b)), allowance_m,
                     tuple(_judge(results)), tuple(only), prov_a, prov_b, TEST, skipped)


def _open_pair(db_a, db_b) -> tuple[Engine, Engine]:
    # Compare revisions first: "B is older" says more than "run db upgrade" on one of them.
    found = {}
    for name, db in (("DB_A", db_a), ("DB_B", db_b)):
        p = probe(database_url(db))
        if p.exists and p.twoterm:
            found[name] = p.revision
    if len(found) == 2 and found["DB_A"] != found["DB_B"]:
        raise SchemaMismatch(f"DB_A is at schema revision {found['DB_A']}, DB_B at {found['DB_B']}: compare needs both at this "
                             f"twoterm's ({head_revision()}); upgrade a copy of the older one (twoterm db upgrade --db COPY)")
    ea = open_engine(db_a, create=False, readonly=True)
    try:
        eb = open_engine(db_b, create=False, readonly=True)
    except BaseException:
        ea.dispose()
        raise
    return ea, eb


def _arms(conn: Connection) -> dict[int, dict]:
    rows = conn.execute(text("SELECT a.id, a.config_hash, a.config_json, "
                             "(SELECT COUNT(*) FROM episodes e WHERE e.arm_id = a.id) FROM arms a ORDER BY a.id"))
    out = {}
    for i, h, j, n in rows:
        c = ArmConfig.from_json(j)
        out[int(i)] = {"id": int(i), "hash": h, "config": c, "episodes": int(n)}
    return out


def _select(arms: dict[int, dict], workcell: str | None, tokens: tuple[str, ...], ids: bool,
            id_hashes: set[str] = frozenset()) -> list[int]:
    """Return the ids of the arms the filters keep (arm ids in tokens name arms of DB_A; B keeps their hashes)."""
    out = []
    for i, a in arms.items():
        c: ArmConfig = a["config"]
        if workcell and c.workcell != workcell:
            continue
        if tokens and not any(_hits(t, i, a["hash"], c, ids, id_hashes) for t in tokens):
            continue
        out.append(i)
    return out


def _hits(token: str, arm_id: int, h: str, c: ArmConfig, ids: bool, id_hashes: set[str]) -> bool:
    t = token.strip().lower().replace("-", "_")
    if t.isdigit():
        return arm_id == int(t) if ids else h in id_hashes
    if len(t) >= 6 and all(ch in "0123456789abcdef" for ch in t) and h.startswith(t):
        return True
    return t == c.predicate or (c.fallback is not None and t == c.fallback)


def check_arm_tokens(tokens: Iterable[str]) -> tuple[str, ...]:
    """Return the --arm tokens, raising InputError for one that is no id, hash prefix or predicate/fallback name."""
    from ...filter.registry import FALLBACKS, PREDICATES

    out = []
    for tok in tokens:
        t = tok.strip().lower().replace("-", "_")
        hexish = len(t) >= 6 and all(ch in "0123456789abcdef" for ch in t)
        if not (t.isdigit() or hexish or t == "none" or t in PREDICATES or t in FALLBACKS):
            raise InputError(f"--arm {tok!r}: give an arm id of DB_A, a config-hash prefix (6+ hex digits), or one of "
                             + ", ".join(["none", *PREDICATES, *FALLBACKS]))
        out.append(t)
    return tuple(out)


def _lone(db: str, a: dict) -> LoneArm:
    c: ArmConfig = a["config"]
    return LoneArm(db, a["id"], a["hash"], c.workcell, c.policy, arm_label(c), a["episodes"])


# -- one arm ---------------------------------------------------------------------

def _episodes(conn: Connection, arm_id: int) -> dict[int, tuple]:
    cols = ", ".join(_EPISODE_COLS)
    rows = conn.execute(text(f"SELECT seed, {cols} FROM episodes WHERE arm_id = :a"), {"a": arm_id})
    return {int(r[0]): tuple(r[1:]) for r in rows}


def _grouped(conn: Connection, table: str, cols: list[str], key: tuple[str, ...], arm_id: int) -> Iterator[tuple[int, list]]:
    """Yield (seed, rows) per episode of the arm in seed order, streaming: one episode's rows in memory at a time."""
    sel = ", ".join(f"x.{c}" for c in cols)
    order = ", ".join(f"x.{k}" for k in key)
    # Table and column names are the models' own, never user input.
    res = conn.execution_options(stream_results=True, max_row_buffer=4096).execute(text(
        f"SELECT e.seed, {sel} FROM episodes e JOIN {table} x ON x.episode_id = e.id "
        f"WHERE e.arm_id = :a ORDER BY e.seed, {order}"), {"a": arm_id})
    try:
        for seed, rows in itertools.groupby(res, key=lambda r: r[0]):
            yield int(seed), [tuple(r[1:]) for r in rows]
    finally:
        res.close()


def _differing(ga: Iterator[tuple[int, list]], gb: Iterator[tuple[int, list]], common: set[int]) -> Iterator[tuple[int, list, list]]:
    """Yield (seed, rows A, rows B) for the common seeds whose rows differ (an absent group is no rows)."""
    sentinel = (math.inf, [])
    a, b = next(ga, sentinel), next(gb, sentinel)
    while a is not sentinel or b is not sentinel:
        seed = min(a[0], b[0])
        ra = a[1] if a[0] == seed else []
        rb = b[1] if b[0] == seed else []
        if seed in common and ra != rb:
            yield int(seed), ra, rb
        if a[0] == seed:
            a = next(ga, sentinel)
        if b[0] == seed:
            b = next(gb, sentinel)


def _changed_columns(table: str, cols: list[str], ra: list, rb: list) -> set[str]:
    if len(ra) != len(rb):
        return {f"{table} (row count)"}
    return {f"{table}.{c}" for x, y in zip(ra, rb) for c, u, v in zip(cols, x, y) if u != v}


def _has_rows(conn: Connection, table: str) -> bool:
    # The table names are the models' own, never user input.
    return conn.execute(text(f"SELECT 1 FROM {table} LIMIT 1")).first() is not None


def _compare_arm(ca: Connection, cb: Connection, a: dict, b: dict, allowance_m: float,
                 tables: tuple = _TABLES) -> ArmAgreement:
    ep_a, ep_b = _episodes(ca, a["id"]), _episodes(cb, b["id"])
    common = set(ep_a) & set(ep_b)
    differ: set[int] = set()
    changed: set[str] = set()
    for s in common:
        if ep_a[s] != ep_b[s]:
            differ.add(s)
            changed |= {f"episodes.{c}" for c, u, v in zip(_EPISODE_COLS, ep_a[s], ep_b[s]) if u != v}
    for table, cols, key in tables:
        for s, ra, rb in _differing(_grouped(ca, table, cols, key, a["id"]), _grouped(cb, table, cols, key, b["id"]), common):
            differ.add(s)
            changed |= _changed_columns(table, cols, ra, rb)
    i_status, i_success, i_tight = (_EPISODE_COLS.index(c) for c in ("status", "success", "tightest_clearance_m"))
    ok = sorted(s for s in common if ep_a[s][i_status] == "ok" and ep_b[s][i_status] == "ok")

    def hazard(row) -> bool:
        return row[i_tight] is not None and row[i_tight] <= allowance_m

    sb = sum(1 for s in ok if bool(ep_a[s][i_success]) and not bool(ep_b[s][i_success]))
    sc = sum(1 for s in ok if not bool(ep_a[s][i_success]) and bool(ep_b[s][i_success]))
    hb = sum(1 for s in ok if hazard(ep_a[s]) and not hazard(ep_b[s]))
    hc = sum(1 for s in ok if not hazard(ep_a[s]) and hazard(ep_b[s]))
    diffs = [abs(ep_a[s][i_tight] - ep_b[s][i_tight]) for s in ok
             if ep_a[s][i_tight] is not None and ep_b[s][i_tight] is not None]
    c: ArmConfig = a["config"]
    return ArmAgreement(
        config_hash=a["hash"], workcell=c.workcell, policy=c.policy, label=arm_label(c), arm_a=a["id"], arm_b=b["id"],
        seeds_a=len(ep_a), seeds_b=len(ep_b), common=len(common), identical=len(common) - len(differ),
        outcome_pairs=len(ok), success_b=sb, success_c=sc, p_success=mcnemar_exact(sb, sc), hazard_b=hb, hazard_c=hc,
        p_hazard=mcnemar_exact(hb, hc), max_tightest_diff_m=max(diffs) if diffs else None,
        columns_differ=tuple(sorted(changed)),
    )


def holm(ps: list[float]) -> list[float]:
    """Return Holm-Bonferroni-adjusted p-values, in the order given (each <= 1, monotone in the raw order)."""
    m = len(ps)
    order = sorted(range(m), key=lambda i: ps[i])
    out = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * ps[i]))
        out[i] = running
    return out


def _judge(results: list[ArmAgreement]) -> list[ArmAgreement]:
    adj = holm([p for r in results for p in (r.p_success, r.p_hazard)])
    out = []
    for k, r in enumerate(results):
        ps, ph = adj[2 * k], adj[2 * k + 1]
        if r.common == 0:
            verdict = NO_COMMON_SEEDS
        elif r.identical == r.common:
            verdict = VERDICTS[0]
        elif r.success_b + r.success_c + r.hazard_b + r.hazard_c == 0:
            verdict = VERDICTS[1]
        elif min(ps, ph) < ALPHA:
            verdict = VERDICTS[3]
        else:
            verdict = VERDICTS[2]
        out.append(ArmAgreement(**{**asdict(r), "p_success_holm": ps, "p_hazard_holm": ph, "verdict": verdict}))
    return out


# -- output -----------------------------------------------------------------------

def _mm(x: float | None) -> str:
    return "" if x is None else f"{x * 1000:.3g}"


def _p(x: float) -> str:
    return f"{x:.3g}"


COLUMNS = ("arm A", "arm B", "workcell", "policy", "arm", "seeds A", "seeds B", "common", "identical",
           "success b/c", "p success (Holm)", "hazard b/c", "p hazard (Holm)", "max tightest diff mm", "verdict")


def rows(ag: Agreement) -> list[list[str]]:
    """Return the display rows of the matched arms (COLUMNS)."""
    return [[str(r.arm_a), str(r.arm_b), r.workcell, r.policy, r.label, str(r.seeds_a), str(r.seeds_b), str(r.common),
             str(r.identical), f"{r.success_b}/{r.success_c}", _p(r.p_success_holm), f"{r.hazard_b}/{r.hazard_c}",
             _p(r.p_hazard_holm), _mm(r.max_tightest_diff_m), r.verdict] for r in ag.arms]


def _provenance_lines(ag: Agreement) -> list[str]:
    out = []
    for name, url, groups in (("A", ag.a, ag.provenance_a), ("B", ag.b, ag.provenance_b)):
        out.append(f"- {name}: {url}")
        out += [f"  - runs {', '.join(map(str, ids))}: {p.summary()}" for p, ids in groups]
    return out


def summary(ag: Agreement) -> str:
    """Return one line: how many matched arms got each verdict, and how many arms are in one database only."""
    parts = [f"{n} {v}" for v, n in ag.counts().items() if n]
    lone = f"; {len(ag.only)} arms in one database only" if ag.only else ""
    skipped = f"; not compared: {', '.join(ag.not_compared)}" if ag.not_compared else ""
    return f"{len(ag.arms)} matched arm{'s' if len(ag.arms) != 1 else ''}: " + ", ".join(parts) + lone + skipped


def to_markdown(ag: Agreement) -> str:
    """Return the comparison as Markdown: the matched arms, the arms in one database only, the test, provenance."""
    lines = [f"**Comparison of A = {ag.a} and B = {ag.b}** (hazard allowance {ag.allowance_m * 1000:g} mm)", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "|".join("---" for _ in COLUMNS) + "|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows(ag)]
    lines += ["", summary(ag) + "."]
    diff = [r for r in ag.arms if r.columns_differ]
    if diff:
        lines += ["", "Columns that differ:"]
        lines += [f"- arm {r.arm_a}/{r.arm_b} ({r.label}): {', '.join(r.columns_differ)}" for r in diff]
    if ag.only:
        lines += ["", "Arms in one database only:"]
        lines += [f"- {x.db} arm {x.arm} ({x.workcell}, {x.policy}, {x.label}; {x.episodes} episodes; {x.config_hash[:12]})"
                  for x in ag.only]
    lines += ["", f"Test: {ag.test}. b/c: discordant pairs (A only / B only). Identical: equal in every stored column but "
                  "row ids, run ids, wall time and inherited steps.", "", "Provenance:", *_provenance_lines(ag)]
    return "\n".join(lines) + "\n"


def _records(ag: Agreement) -> list[dict]:
    out = []
    for r in ag.arms:
        d = {}
        for k, v in asdict(r).items():
            if k == "max_tightest_diff_m":
                k, v = "max_tightest_diff_mm", None if v is None else v * 1000
            d[k] = " ".join(v) if k == "columns_differ" else v
        out.append(d)
    return out


def to_csv(ag: Agreement) -> str:
    """Return one CSV row per matched arm (raw and Holm-adjusted p, counts, verdict); lone arms are in md and json."""
    import csv
    import io

    recs = _records(ag)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = list(recs[0]) if recs else []
    w.writerow(cols)
    for r in recs:
        w.writerow(["" if r[c] is None else (repr(r[c]) if isinstance(r[c], float) else r[c]) for c in cols])
    return buf.getvalue()


def _prov_json(groups) -> list[dict]:
    return [{"runs": ids, "provenance": p.to_dict()} for p, ids in groups]


def to_json(ag: Agreement) -> str:
    """Return the whole comparison as JSON."""
    doc = {"a": ag.a, "b": ag.b, "allowance_mm": ag.allowance_m * 1000, "test": ag.test, "identical": ag.identical,
           "verdicts": ag.counts(), "arms": _records(ag), "only": [asdict(x) for x in ag.only],
           "not_compared": list(ag.not_compared),
           "provenance": {"a": _prov_json(ag.provenance_a), "b": _prov_json(ag.provenance_b)}}
    return json.dumps(doc, indent=1) + "\n"


__all__ = ["ALPHA", "Agreement", "ArmAgreement", "LoneArm", "NoCommonArms", "SchemaMismatch", "TEST", "VERDICTS",
           "check_arm_tokens", "compare_databases", "holm", "summary", "to_csv", "to_json", "to_markdown"]
