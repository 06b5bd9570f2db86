"""The paper's analyses beyond one table per experiment: pooled baselines, a second allowance, the composite
sweep and predicate against predicate.

Every table here is built from stored episodes on matched seeds, as the
others (.tables): a comparison is McNemar's exact test with its discordant
counts, the MDD and the paired difference with its 95% interval (.compare),
on every seed its two arms share (seeds are matched per comparison, not per
table). Pooled tables pool (workcell, seed) pairs: a pooled arm holds each
bench's episodes keyed by (workcell, seed), so a pair is still the same
episode seed run under both arms.
"""

from __future__ import annotations

from collections import defaultdict
from itertools import combinations

from ...filter.registry import label
from .compare import MDD_NOTE, cells, columns, compare, power_note, record
from .data import ArmData
from .tables import (N_NOTE, TableData, _arm_record, _condition, _group, _margin_cell, _n_title, _notes, _rates_record,
                     _safe, _sort_key, as_reference, dropped_notes, frontier_table, mm, n_range, on_pairs, pct, rate)

#: The paper re-scores the frontier bench's episodes at a second allowance, 50 mm (section "Evaluation allowance").
SECOND_ALLOWANCE_M = 0.050
#: The conjunctive reference of the geometric baselines: the paper's main conjunctive operating point, 20 mm.
BASELINE_REFERENCE_M = 0.020
#: Predicates that are the conjunctive predicate's single-region baselines (section "Geometric baselines").
BASELINE_PREDICATES = ("single_terminal", "two_site", "midpoint", "gap_box")
#: The predicate families whose frontiers the paper compares (section "Safety-utility frontier").
FAMILIES = ("conjunctive", "two_site", "composite")


def pooled(arms: list[ArmData], key_id: int | None = None) -> ArmData:
    """Return one arm whose episodes are ``arms``' episodes keyed by (workcell, seed): the same operating point pooled."""
    a0 = arms[0]
    eps, errors, act, act_seeds = {}, set(), defaultdict(int), {}
    for a in arms:
        for s, e in a.episodes.items():
            eps[(a.config.workcell, s)] = e
        errors |= {(a.config.workcell, s) for s in a.error_seeds}
        for k, n in a.activations.items():
            act[k] += n
        for s, c in a.activation_seeds.items():
            act_seeds[(a.config.workcell, s)] = c
    return ArmData(a0.id if key_id is None else key_id, a0.config, eps, errors, dict(act), act_seeds,
                   any(a.refined for a in arms))


def _point(a: ArmData) -> tuple:
    """Return an arm's operating point without its workcell: what pools across benches."""
    c = a.config
    return (c.predicate, c.margin_m, c.floor_m, c.fallback, str(sorted(c.fallback_params.items())), c.noise_kind,
            c.noise_sigma_m)


def _fixed_groups(arms: list[ArmData]) -> dict[str, list[ArmData]]:
    """Return the exact-geometry arms on fixed benches (condition 'fixed'), by policy."""
    out: dict[str, list[ArmData]] = defaultdict(list)
    for a in arms:
        if a.n and a.config.noise_kind == "none" and _condition(a.config) == "fixed":
            out[a.config.policy].append(a)
    return dict(out)


def _pool_points(group: list[ArmData], keep) -> tuple[dict[tuple, ArmData], list[str]]:
    """Return the operating points ``keep`` accepts that every bench of ``group`` ran, each pooled over the benches.

    The benches are those with an unfiltered arm (every bench when none has
    one). A pooled arm holds every episode of its point, keyed by (workcell,
    seed); a comparison pairs the keys its two arms share (seeds are matched
    per comparison, not per table). Also returns the benches pooled.
    """
    benches = sorted({a.config.workcell for a in group if not a.config.filtered} or {a.config.workcell for a in group})
    by_point: dict[tuple, dict[str, ArmData]] = defaultdict(dict)
    for a in group:
        if keep(a):
            by_point[_point(a)][a.config.workcell] = a
    by_point = {k: v for k, v in by_point.items() if set(v) == set(benches)}
    return {k: pooled([v[w] for w in benches]) for k, v in by_point.items()}, benches


def _pool_notes(policy: str, allowance_m: float, benches: list[str], arms: list[ArmData], shown: list[ArmData],
                extra: list[str]) -> list[str]:
    ns = [a.n for a in shown]
    out = [f"workcells: {', '.join(benches)} (pooled)", f"policy: {policy}", f"hazard allowance: {mm(allowance_m)} mm",
           f"matched episodes: {n_range(ns)} (workcell, seed) pairs"]
    out += dropped_notes(arms, shown) + extra + [N_NOTE, MDD_NOTE]
    warn = power_note(min(ns, default=0))
    if warn:
        out.append(warn)
    return out


def _ctx(policy: str, allowance_m: float, benches: list[str], n: int) -> dict:
    return {"workcell": ", ".join(benches), "policy": policy, "allowance_mm": round(allowance_m * 1000, 6), "n": n}


def matched_hazard(candidates: list[ArmData], target: float, allowance_m: float) -> ArmData:
    """Return the candidate whose hazard rate is closest to ``target`` (ties: the smaller margin, then the lower id)."""
    return min(candidates, key=lambda a: (abs(a.hazard_rate(allowance_m) - target), a.config.margin_m or 0, a.id))


def baselines_tables(arms: list[ArmData], allowance_m: float,
                     reference_m: float = BASELINE_REFERENCE_M) -> list[TableData]:
    """Return, per policy, the geometric baselines at matched hazard and the contact monitor, pooled over the fixed benches.

    The reference is the conjunctive predicate with retreat at ``reference_m``
    (else its smallest stored margin); for each baseline predicate the margin
    whose pooled hazard rate is closest to the reference's is compared with it
    on the pooled matched seeds. The contact monitor is compared with the
    unfiltered policy: the episodes it loses (b) and gains (c).
    """
    out = []
    for pol, group in sorted(_fixed_groups(arms).items()):
        points, benches = _pool_points(
            group, lambda a: not a.config.filtered or (a.config.fallback == "retreat" and a.config.predicate in
                                                        ("conjunctive", "contact", *BASELINE_PREDICATES)))
        base = next((a for k, a in points.items() if k[0] == "none"), None)
        conj = [a for k, a in points.items() if k[0] == "conjunctive"]
        if conj:
            ref = next((a for a in conj if a.config.margin_m is not None and abs(a.config.margin_m - reference_m) < 1e-9),
                       min(conj, key=lambda a: a.config.margin_m or 0))
            out.append(_baselines_table(pol, ref, base, points, benches, allowance_m))
        contact = next((a for k, a in points.items() if k[0] == "contact"), None)
        if contact is not None and base is not None:
            out.append(_contact_table(pol, base, contact, benches, allowance_m))
    return out


def _baselines_table(pol, ref, base, points, benches, allowance_m) -> TableData:
    target = ref.hazard_rate(allowance_m)
    cols = ["Predicate", "Margin mm", "n", "Success", "Hazard", "Interv.", *columns("success vs conjunctive"),
            *columns("hazard vs conjunctive")]
    rows, vals, recs, cand_notes, members, shown = [], [], [], [], [], []

    def add(full: ArmData, cmp: bool, role: str) -> None:
        cs = compare(ref.success_by_seed(), full.success_by_seed()) if cmp else None
        ch = compare(ref.hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m)) if cmp else None
        # A compared row on its pairs with the reference; the reference on its pairs some row uses; no filter beside it.
        a = as_reference(ref, matched) if full is ref else on_pairs(full, ref)
        members.append(full)
        shown.append(a)
        iv = a.intervention_rate() if a.config.filtered else None
        rows.append([label(a.config.predicate), mm(a.config.margin_m), str(a.n), rate(a.success_rate()),
                     rate(a.hazard_rate(allowance_m)), pct(iv) if iv is not None else "--", *cells(cs, a.n), *cells(ch, a.n)])
        vals.append({"predicate": a.config.predicate, "margin_m": a.config.margin_m, "role": role, "n": a.n,
                     "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m), "intervention": iv,
                     "success_vs_conjunctive": cs.result if cs else None, "hazard_vs_conjunctive": ch.result if ch else None})
        rec = {**_ctx(pol, allowance_m, benches, a.n), **_arm_record(a), "role": role, **_rates_record(a, allowance_m),
               **record("success_vs_conjunctive", cs), **record("hazard_vs_conjunctive", ch)}
        rec["arm_id"] = None  # a pooled row is several arms, one per bench
        recs.append(rec)

    matched = []
    for p in BASELINE_PREDICATES:
        cands = sorted((a for k, a in points.items() if k[0] == p), key=lambda a: a.config.margin_m or 0)
        if not cands:
            continue
        best = matched_hazard(cands, target, allowance_m)
        cand_notes.append(f"{label(p)}: " + ", ".join(f"{mm(a.config.margin_m)} mm hazard {rate(a.hazard_rate(allowance_m))}"
                                                       for a in cands) + f" (matched: {mm(best.config.margin_m)} mm)")
        matched.append(best)
    if base is not None:
        add(base, False, "unfiltered")
    add(ref, False, "reference")
    for best in matched:
        add(best, True, "matched")
    extra = [f"reference: conjunctive at {mm(ref.config.margin_m)} mm with retreat, hazard {rate(target)}; each baseline "
             "(retreat) at its stored margin whose pooled hazard rate is closest to the reference's", *cand_notes,
             "p, b/c and d: vs the conjunctive reference on the pooled matched seeds; the unfiltered row on its pairs with "
             "the reference"]
    return TableData(f"baselines_fixed_{_safe(pol)}",
                     _n_title("Geometric baselines at matched hazard, fixed benches pooled", [a.n for a in shown]),
                     cols, rows, _pool_notes(pol, allowance_m, benches, members, shown, extra), vals, recs)


def _contact_table(pol, base, contact, benches, allowance_m) -> TableData:
    cs = compare(base.success_by_seed(), contact.success_by_seed())
    ch = compare(base.hazard_by_seed(allowance_m), contact.hazard_by_seed(allowance_m))
    cols = ["Filter", "n", "Success", "Hazard", "Interv.", "Contact-free hazard", "Lost/gained", *columns("success vs none"),
            *columns("hazard vs none")]
    rows, vals, recs, shown = [], [], [], []
    for full, c_s, c_h in ((base, None, None), (contact, cs, ch)):
        a = on_pairs(full, contact if full is base else base)
        shown.append(a)
        cf = a.contact_free_share(allowance_m)
        iv = a.intervention_rate() if a.config.filtered else None
        rows.append([label(a.config.predicate), str(a.n), rate(a.success_rate()), rate(a.hazard_rate(allowance_m)),
                     pct(iv) if iv is not None else "--", pct(cf), f"{c_s.result.b}/{c_s.result.c}" if c_s else "--",
                     *cells(c_s, a.n), *cells(c_h, a.n)])
        vals.append({"predicate": a.config.predicate, "n": a.n, "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m),
                     "intervention": iv, "contact_free": cf, "lost": c_s.result.b if c_s else None,
                     "gained": c_s.result.c if c_s else None, "success_vs_none": c_s.result if c_s else None,
                     "hazard_vs_none": c_h.result if c_h else None})
        rec = {**_ctx(pol, allowance_m, benches, a.n), **_arm_record(a), **_rates_record(a, allowance_m),
               "contact_free_share": None if cf != cf else cf,
               "lost": c_s.result.b if c_s else None, "gained": c_s.result.c if c_s else None,
               **record("success_vs_none", c_s), **record("hazard_vs_none", c_h)}
        rec["arm_id"] = None
        recs.append(rec)
    extra = ["Lost/gained: successful episodes of the unfiltered policy the monitor loses (b) and failed ones it turns "
             "into successes (c)", "contact-free hazard: share of hazard episodes with no step within the allowance in "
             "contact with a module"]
    return TableData(f"contact_fixed_{_safe(pol)}", _n_title("Contact monitor, fixed benches pooled", [a.n for a in shown]),
                     cols, rows, _pool_notes(pol, allowance_m, benches, [base, contact], shown, extra), vals, recs)


def second_allowance_tables(arms: list[ArmData], allowance_m: float = SECOND_ALLOWANCE_M) -> list[TableData]:
    """Return the frontier bench's frontier table re-scored at ``allowance_m`` from the same stored clearances."""
    out = []
    for (wc, pol), g in _group(arms).items():
        plain = [a for a in g if a.config.noise_kind == "none"]
        if _condition(g[0].config) == "frontier" and any(a.config.filtered for a in plain):
            t = frontier_table(plain, allowance_m, f"rescored_{mm(allowance_m)}mm_{_safe(wc)}_{_safe(pol)}",
                           f"Predicate-margin frontier on {wc}, re-scored at {mm(allowance_m)} mm", wc)
            t.notes.append(f"the same episodes as the frontier table, hazard re-scored at {mm(allowance_m)} mm from the "
                           "stored clearances (nothing re-simulated)")
            out.append(t)
    return out


def composite_sweep_tables(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return, per workcell and policy with a composite floor sweep, the composite's curve from conjunctive to two-site.

    One row per composite span margin and floor (no floor: the conjunctive
    endpoint; floor = margin: the two-site endpoint), with retreat on exact
    geometry; each row compared on the same seeds with the conjunctive and the
    two-site arm at its span margin, where those ran: an endpoint row should
    match its predicate episode for episode.
    """
    out = []
    for (wc, pol), g in _group(arms).items():
        plain = [a for a in g if a.n and a.config.noise_kind == "none" and
                 (not a.config.filtered or (a.config.fallback == "retreat" and a.config.predicate in FAMILIES))]
        comp = [a for a in plain if a.config.predicate == "composite"]
        by_margin: dict[float, set] = defaultdict(set)
        for a in comp:
            by_margin[a.config.margin_m].add(a.config.floor_m)
        if not any(len(f) >= 3 for f in by_margin.values()):
            continue
        ref = {(a.config.predicate, a.config.margin_m): a for a in plain if a.config.predicate in ("conjunctive", "two_site")}
        cols = ["Margin mm", "Floor mm", "Endpoint", "n", "Success", "Hazard", "Interv.", *columns("hazard vs conjunctive"),
                *columns("hazard vs two-site")]
        rows, vals, recs, members, shown = [], [], [], [], []
        for full in sorted((a for a in plain if a.config.predicate == "composite"), key=_sort_key):
            m, f = full.config.margin_m, full.config.floor_m
            end = "conjunctive" if f is None else "two-site" if abs(f - m) < 1e-12 else ""
            cc = ct = None
            if ("conjunctive", m) in ref:
                cc = compare(ref[("conjunctive", m)].hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m))
            if ("two_site", m) in ref:
                ct = compare(ref[("two_site", m)].hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m))
            # The row's rates on the pairs of its first comparison (the conjunctive arm, else the two-site arm).
            a = on_pairs(full, ref.get(("conjunctive", m)) or ref.get(("two_site", m)))
            members.append(full)
            shown.append(a)
            rows.append([_margin_cell(a), "none" if f is None else mm(f), end, str(a.n), rate(a.success_rate()),
                         rate(a.hazard_rate(allowance_m)), pct(a.intervention_rate()), *cells(cc, a.n), *cells(ct, a.n)])
            vals.append({"margin_m": m, "floor_m": f, "endpoint": end or None, "success": a.success_rate(), "n": a.n,
                         "hazard": a.hazard_rate(allowance_m), "vs_conjunctive": cc.result if cc else None,
                         "vs_two_site": ct.result if ct else None})
            recs.append({"workcell": wc, "policy": pol, "allowance_mm": round(allowance_m * 1000, 6), "n": a.n,
                         **_arm_record(a), "endpoint": end or None, **_rates_record(a, allowance_m),
                         **record("hazard_vs_conjunctive", cc), **record("hazard_vs_two_site", ct)})
        notes = _notes(wc, pol, allowance_m, members, shown,
                       "composite with retreat, span margin and per-terminal floor; no floor is the conjunctive endpoint, "
                       "floor = margin the two-site endpoint; p, b/c and d against the conjunctive and two-site arms at the "
                       "row's span margin (an endpoint should show b/c 0/0); n: a row on its pairs with the conjunctive "
                       "arm at its span margin, else the two-site arm")
        out.append(TableData(f"composite_sweep_{_safe(wc)}_{_safe(pol)}",
                             _n_title(f"Composite sweep on {wc}: span margin and floor", [a.n for a in shown]), cols, rows,
                             notes, vals, recs))
    return out


def _op_text(a: ArmData) -> str:
    c = a.config
    text = f"{label(c.predicate)} {mm(c.margin_m)}" + (f"/{mm(c.floor_m)}" if c.floor_m is not None else "") + " mm"
    return text + (", no floor" if c.predicate == "composite" and c.floor_m is None else "")


def predicate_pairs(points: list[ArmData], allowance_m: float) -> list[tuple[str, ArmData, ArmData]]:
    """Return the (basis, A, B) pairs the predicate-against-predicate table compares.

    Same margin: two arms of different predicates at one margin (the
    composite's span margin). Matched hazard: for each arm of one family, the
    arm of each other family whose hazard rate is closest (ties: the smaller
    margin); a pair found from both sides is listed once.
    """
    out, seen = [], set()
    fams = sorted({a.config.predicate for a in points}, key=lambda p: FAMILIES.index(p) if p in FAMILIES else 9)
    by = {p: sorted((a for a in points if a.config.predicate == p), key=_sort_key) for p in fams}
    for p, q in combinations(fams, 2):
        for a in by[p]:
            for b in by[q]:
                if a.config.margin_m is not None and a.config.margin_m == b.config.margin_m:
                    out.append(("same margin", a, b))
    for p in fams:
        for q in fams:
            if p == q:
                continue
            for a in by[p]:
                b = matched_hazard(by[q], a.hazard_rate(allowance_m), allowance_m)
                x, y = (a, b) if fams.index(p) < fams.index(q) else (b, a)
                if (x.id, y.id) not in seen:
                    seen.add((x.id, y.id))
                    out.append(("matched hazard", x, y))
    return out


def predicate_tables(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return, per workcell and policy with two or more predicate families, each predicate's points against the others'.

    Exact geometry, retreat; each pair on the seeds its two arms share (its n).
    """
    out = []
    for (wc, pol), g in _group(arms).items():
        if _condition(g[0].config) == "carried":
            continue
        pts = [a for a in g if a.n and a.config.filtered and a.config.noise_kind == "none" and a.config.fallback == "retreat"
               and a.config.predicate in FAMILIES]
        if len({a.config.predicate for a in pts}) < 2:
            continue
        cols = ["A", "B", "Basis", "n", "Success A", "Success B", *columns("success"), "Hazard A", "Hazard B",
                *columns("hazard")]
        rows, vals, recs, members, shown = [], [], [], [], []
        for basis, a_full, b_full in predicate_pairs(pts, allowance_m):
            # Each pair on the seeds its two arms share, its rates too; the pair is chosen on each arm's full rates.
            a, b = on_pairs(a_full, b_full), on_pairs(b_full, a_full)
            members += [a_full, b_full]
            shown += [a, b]
            cs = compare(a.success_by_seed(), b.success_by_seed())
            ch = compare(a.hazard_by_seed(allowance_m), b.hazard_by_seed(allowance_m))
            rows.append([_op_text(a), _op_text(b), basis, str(a.n), rate(a.success_rate()), rate(b.success_rate()),
                         *cells(cs, a.n), rate(a.hazard_rate(allowance_m)), rate(b.hazard_rate(allowance_m)), *cells(ch, a.n)])
            vals.append({"basis": basis, "a": a.id, "b": b.id, "n": a.n, "success": cs.result, "hazard": ch.result})
            rec = {"workcell": wc, "policy": pol, "allowance_mm": round(allowance_m * 1000, 6), "n": a.n, "basis": basis}
            for side, x in (("a", a), ("b", b)):
                rec.update({f"{side}_{k}": v for k, v in _arm_record(x).items() if k not in ("noise_kind", "noise_sigma_mm")})
                rec.update({f"{side}_success": x.success_rate(), f"{side}_hazard": x.hazard_rate(allowance_m)})
            rec.update({**record("success", cs), **record("hazard", ch)})
            recs.append(rec)
        notes = _notes(wc, pol, allowance_m, members, shown,
                       "exact geometry, retreat; same margin: both at one margin (the composite's span margin); matched "
                       "hazard: B is the other family's point with the hazard rate closest to A's; p, b/c: b where only A "
                       "had the outcome; d: B's rate minus A's; n: the seeds A and B share")
        out.append(TableData(f"predicates_{_safe(wc)}_{_safe(pol)}",
                             _n_title(f"Predicate against predicate on {wc}", [a.n for a in shown]), cols, rows, notes, vals,
                             recs))
    return out


def analyses(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return every analysis table the stored arms support."""
    second = second_allowance_tables(arms) if abs(allowance_m - SECOND_ALLOWANCE_M) > 1e-12 else []
    return [*baselines_tables(arms, allowance_m), *second, *composite_sweep_tables(arms, allowance_m),
            *predicate_tables(arms, allowance_m)]
