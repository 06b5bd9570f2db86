"""The paper's tables, built from stored arms on matched seeds.

Every table states its workcell, policy, allowance and number of matched
episodes (n, also in its title); each comparison gives McNemar's p with its
discordant counts, the minimum detectable difference and the paired
difference with its 95% interval (see .compare), and each row a flat record
of numbers for the CSV export. Seeds are matched per comparison, not per
table: a comparison of two arms uses every seed both ran ok, so extending two
arms to more seeds gives their comparison all of them whatever the other arms
ran. A row's rates are on the seeds its arm shares with its reference (its n,
a column of every comparison table); a reference row's on its seeds that some
comparison uses. Seeds a table leaves out (an episode that ended in a
simulation error, a seed an arm ran but its reference did not) are counted in
its notes, never silently.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from ...arms import ArmConfig
from ...filter.registry import FALLBACKS, fallback_param_names, label, occupancy_predicates
from .compare import MDD_NOTE, cells, columns, compare, outcome, pct, power_note, pp, pval, record
from ...policies.registry import label as policy_label
from ...workcells.spec import WorkcellError, WorkcellSpec, load
from .data import ArmData, frontier_arms, noise_operating_points, off_frontier_arms, pooled_activations

#: The paper scores the carried-objects comparison at a 10 mm allowance.
CARRIED_ALLOWANCE_M = 0.010


@dataclass
class TableData:
    """A rendered-agnostic table: title, column names, string cells, notes, and raw values for tests."""

    key: str  # file stem: reach, frontier_<workcell>, ...
    title: str
    columns: list[str]
    rows: list[list[str]]
    notes: list[str] = field(default_factory=list)
    values: list[dict] = field(default_factory=list)  # unformatted numbers per row
    #: One flat dict of numbers per row for the CSV export (context, counts, Wilson bounds, discordant counts).
    records: list[dict] = field(default_factory=list)


def mm(x_m: float | None) -> str:
    return "--" if x_m is None else f"{x_m * 1000:g}"


def rate(x: float) -> str:
    return "--" if x != x else f"{x:.3f}"


def stored_spec(c: ArmConfig) -> WorkcellSpec | None:
    """Return the workcell an arm ran: its stored content, or (for arms stored before it was kept) the built-in by name."""
    if c.workcell_spec:
        return WorkcellSpec.from_data(c.workcell_spec)
    try:
        return load(c.workcell)
    except WorkcellError:
        return None


def _condition(c: ArmConfig) -> str:
    spec = stored_spec(c)
    return spec.condition if spec else "custom"


def on_pairs(a: ArmData, ref: ArmData | None) -> ArmData:
    """Return ``a`` on the seeds it shares with ``ref``: the pairs of their comparison (``a`` itself without a reference)."""
    if ref is None or ref is a:
        return a
    return a.restrict(set(a.episodes) & set(ref.episodes))


def as_reference(ref: ArmData, compared: list[ArmData]) -> ArmData:
    """Return the reference ``ref`` on its seeds that some arm of ``compared`` shares (all of them when none is compared).

    A seed only the reference ran enters no comparison, so its row leaves it
    out as the other rows do.
    """
    others = [a for a in compared if a is not ref and a.id != ref.id]
    if not others:
        return ref
    return ref.restrict(set(ref.episodes) & set().union(*(set(a.episodes) for a in others)))


def dropped_notes(arms: list[ArmData], shown: list[ArmData]) -> list[str]:
    """Return notes counting the episodes a table leaves out and why.

    ``arms`` are the table's arms with all their episodes, ``shown`` the same
    arms (by id) as their rows count them.
    """
    errors = set().union(*(a.error_seeds for a in arms)) if arms else set()
    rows: dict[int, int] = {}
    for a in shown:  # an arm on several rows (predicate pairs) is left out of the fewest
        rows[a.id] = max(rows.get(a.id, 0), a.n)
    full = {a.id: a.n for a in arms}
    unpaired = sum(n - rows[i] for i, n in full.items() if i in rows)
    out = []
    if errors:
        out.append(f"{len(errors)} seed(s) dropped: simulation error")
    if unpaired:
        out.append(f"{unpaired} episode(s) left out: their seed was not run (ok) on the row's reference (a reference "
                   "row: on any arm compared with it)")
    return out


def n_range(ns) -> str:
    """Return "64" or "40 to 64": the n of a table's rows."""
    ns = sorted(set(ns))
    if not ns:
        return "0"
    return str(ns[0]) if len(ns) == 1 else f"{ns[0]} to {ns[-1]}"


#: How to read a comparison table's n column.
N_NOTE = ("n: the episodes behind a row's rates, the seeds its arm shares with its reference (a reference row: its "
          "seeds some comparison uses); each comparison uses every seed its two arms share")


def _notes(workcell: str, policy: str, allowance_m: float, arms: list[ArmData], shown: list[ArmData], extra: str = "") -> list[str]:
    """Return a comparison table's notes: context, dropped seeds, how to read n, p (b/c) and MDD, and any power warning.

    ``arms``: the table's arms with all their episodes; ``shown``: as the rows count them (their n).
    """
    ns = [a.n for a in shown]
    out = [f"workcell: {workcell}", f"policy: {policy_label(policy, workcell)}", f"hazard allowance: {mm(allowance_m)} mm",
           f"matched episodes: {n_range(ns)}"]
    out += dropped_notes(arms, shown) + ([extra] if extra else []) + [N_NOTE, MDD_NOTE]
    warn = power_note(min(ns, default=0))
    if warn:
        out.append(warn)
    if any(a.refined for a in arms):
        out.append("*: margin placed by refinement (frontier --refine), on the same seeds")
    return out


def _n_title(title: str, n) -> str:
    """Return the title with its n: one number, or the range of the rows' (a list of them)."""
    return f"{title} (n = {n if isinstance(n, int) else n_range(n)})"


def _context(workcell: str, policy: str, allowance_m: float, n: int) -> dict:
    return {"workcell": workcell, "policy": policy, "allowance_mm": round(allowance_m * 1000, 6), "n": n}


def _mm_num(x_m: float | None) -> float | None:
    return None if x_m is None else round(x_m * 1000, 6)


def _arm_record(a: ArmData) -> dict:
    """Return the arm's CSV columns: every setting two arms of a table can differ in, fallback parameters included.

    Each fallback parameter is a column fallback_<name> (barrier projection's
    alpha, sampled search's to_boundary, ...), so arms that differ only there
    are told apart in the CSV by more than their arm id.
    """
    c = a.config
    rec = {"arm_id": a.id, "predicate": c.predicate, "margin_mm": _mm_num(c.margin_m), "floor_mm": _mm_num(c.floor_m),
           "fallback": c.fallback, "noise_kind": c.noise_kind, "noise_sigma_mm": _mm_num(c.noise_sigma_m),
           "refined": a.refined, "horizon": c.horizon}
    params = _fallback_params(c)
    # Every registered fallback's parameters, empty where they do not apply: one column set in every CSV.
    names = fallback_param_names()
    rec.update({f"fallback_{k}": params.get(k) for k in names})
    rec.update({f"fallback_{k}": v for k, v in sorted(params.items()) if k not in names})
    return rec


def _fallback_params(c: ArmConfig) -> dict:
    # The parameters the arm stored (older arms kept some in extra), as its fallback's declaration reads them.
    e = FALLBACKS.get(c.fallback)
    return e.stored(c.fallback_params, c.extra) if e else dict(c.fallback_params)


def _rates_record(a: ArmData, allowance_m: float) -> dict:
    k_s = sum(e.success for e in a.episodes.values())
    k_h = sum(e.hazard(allowance_m) for e in a.episodes.values())
    rec = {**outcome("success", k_s, a.n), **outcome("hazard", k_h, a.n)}
    steps = a.total_steps()
    rec.update({"interventions": a.interventions() if a.config.filtered else None, "steps": steps,
                "intervention": a.interventions() / steps if a.config.filtered and steps else None})
    return rec


def _margin_cell(a: ArmData) -> str:
    return mm(a.config.margin_m) + ("*" if a.refined else "")


def fallback_label(c: ArmConfig, headline: bool = False) -> str:
    """Return the fallback's display label with every parameter that differs from its declared default.

    ``headline``: also the parameters declared ``headline`` (barrier projection's alpha), as the fallback table shows.
    """
    if not c.fallback:
        return "--"
    e = FALLBACKS.get(c.fallback)
    return e.label_for(_fallback_params(c), headline) if e else label(c.fallback)


def filter_label(a: ArmData) -> str:
    return arm_label(a.config)


def arm_label(c: ArmConfig) -> str:
    """Return the arm's filter in words: predicate, margins, the fallback with each parameter off its default, noise."""
    if not c.filtered:
        return "No filter"
    text = label(c.predicate)
    if c.margin_m is not None:
        text += f", {mm(c.margin_m)}" + (f" and {mm(c.floor_m)}" if c.floor_m is not None else "") + " mm"
    text += f", {fallback_label(c)}"
    if c.noise_kind != "none":
        text += f", {c.noise_kind} {mm(c.noise_sigma_m)} mm"
    return text


def _group(arms: list[ArmData]) -> dict[tuple[str, str], list[ArmData]]:
    """Return arms grouped by (workcell label, policy); one name with two contents gets its digest in the label."""
    digests: dict[str, set[str]] = defaultdict(set)
    for a in arms:
        digests[a.config.workcell].add(a.config.workcell_digest)
    g: dict[tuple[str, str], list[ArmData]] = defaultdict(list)
    for a in arms:
        c = a.config
        name = c.workcell if len(digests[c.workcell]) == 1 else f"{c.workcell} [{c.workcell_digest or 'old'}]"
        g[(name, c.policy)].append(a)
    return dict(g)


def one_reference(arms: list[ArmData]) -> list[ArmData]:
    """Return ``arms`` without unfiltered arms that another unfiltered arm duplicates.

    Two unfiltered arms with one trunk (the same workcell content, policy,
    step cap and backend) are the same episodes: the occupancy experiment's
    arm only counts predicate activations offline beside a plain one. Tables
    other than occupancy show one of them, the one with more episodes (the
    plain one on a tie), in its first place.
    """
    best: dict[tuple, ArmData] = {}
    for a in arms:
        if not a.config.filtered:
            k = a.config.trunk_key()
            cur = best.get(k)
            if cur is None or (a.n, "occupancy" not in a.config.extra) > (cur.n, "occupancy" not in cur.config.extra):
                best[k] = a
    keep = {id(a) for a in best.values()}
    return [a for a in arms if a.config.filtered or id(a) in keep]


def _base(arms: list[ArmData]) -> ArmData | None:
    return next((a for a in arms if not a.config.filtered), None)


def _vs_base(full: ArmData, base: ArmData | None, arms: list[ArmData], allowance_m: float):
    """Return (the row's arm, success and hazard comparisons) of ``full`` against the unfiltered ``base`` of ``arms``.

    A compared row is on its pairs with the base; the base's own row on its seeds some arm of ``arms`` shares.
    """
    if base is None or full is base:
        return (full if base is None else as_reference(full, arms)), None, None
    return (on_pairs(full, base), compare(base.success_by_seed(), full.success_by_seed()),
            compare(base.hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m)))


def arms_table(arms: list[ArmData], allowance_m: float, key: str, title: str, workcell: str | None = None) -> TableData:
    """Return success, hazard, intervention per arm and McNemar p against the unfiltered arm.

    Each filtered row is on the seeds its arm shares with the unfiltered arm
    (its n); the unfiltered row on its seeds some row shares.
    """
    wc, pol = workcell or arms[0].config.workcell, arms[0].config.policy
    members = arms
    base = _base(arms)
    cols = ["Predicate", "Margin mm", "Floor mm", "Fallback", "n", "Success", "Hazard", "Interv.",
            *columns("success", "MDD success", "d success"), *columns("hazard", "MDD hazard", "d hazard")]
    rows, vals, recs, shown = [], [], [], []
    for full in sorted(arms, key=_sort_key):
        c = full.config
        a, cs, ch = _vs_base(full, base, arms, allowance_m)
        shown.append(a)
        ps, ph = (cs.result.p if cs else None), (ch.result.p if ch else None)
        v = {"arm_id": a.id, "predicate": c.predicate, "margin_m": c.margin_m, "floor_m": c.floor_m, "fallback": c.fallback,
             "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m),
             "intervention": a.intervention_rate() if c.filtered else None, "p_success": ps, "p_hazard": ph, "n": a.n,
             "contact_free": a.contact_free_share(allowance_m)}
        vals.append(v)
        recs.append({**_context(wc, pol, allowance_m, a.n), **_arm_record(a), **_rates_record(a, allowance_m),
                     **record("success", cs), **record("hazard", ch)})
        rows.append([label(c.predicate), _margin_cell(a), mm(c.floor_m),
                     fallback_label(c) if c.filtered else "--", str(a.n), rate(v["success"]), rate(v["hazard"]),
                     pct(v["intervention"]) if c.filtered else "--", *cells(cs, a.n), *cells(ch, a.n)])
    notes = _notes(wc, pol, allowance_m, members, shown, "p: McNemar exact vs no filter on matched seeds")
    return TableData(key, _n_title(title, [a.n for a in shown]), cols, rows, notes, vals, recs)


def frontier_members(arms: list[ArmData]) -> tuple[list[ArmData], list[str]]:
    """Return the arms a frontier table shows and a note on the arms it leaves to the fallback table.

    The frontier's arms are those its figure draws (:func:`.data.frontier_arms`:
    the unfiltered arm and each predicate's margin sweep, with retreat unless
    the experiment swept another fallback) and the exact-geometry arms no
    other table of the workcell compares (the contact monitor). An arm at an
    operating point where several fallbacks ran, other than the frontier's
    own, is a fallback-comparison arm: the fallback table shows it.
    """
    on = {a.id for a in frontier_arms(arms)} | {a.id for a in off_frontier_arms(arms)}
    keep = [a for a in arms if a.id in on or not a.n]
    out = [a for a in arms if a.id not in on and a.n]
    notes = []
    fb = [a for a in out if a.config.noise_kind == "none"]
    if fb:
        names = sorted({fallback_label(a.config) for a in fb})
        notes.append(f"{len(fb)} fallback-comparison arm(s) ({', '.join(names)}) are in the fallback table, not here")
    if len(fb) < len(out):
        notes.append(f"{len(out) - len(fb)} arm(s) with a sensing error are in the sensing-error table, not here")
    return keep, notes


def _sort_key(a: ArmData):
    c = a.config
    return (c.filtered, c.predicate, c.noise_kind, c.noise_sigma_m, c.margin_m or 0, c.floor_m if c.floor_m is not None else -1,
            list(FALLBACKS).index(c.fallback) if c.fallback in FALLBACKS else 9,
            str(sorted(c.fallback_params.items())), str(sorted(c.extra.items())))


def reach_table(arms: list[ArmData], allowance_m: float) -> TableData:
    """Return the hazard-reachability table: unfiltered success and tightest simultaneous clearance."""
    cols = ["Workcell", "Conductor", "Pair mm", "Height mm", "Policy", "Episodes", "Success", "Hazard",
            "Contact-free hazard", "Tightest clearance mm"]
    rows, vals, recs = [], [], []
    unfiltered = [a for a in arms if not a.config.filtered]
    for a in sorted(unfiltered, key=lambda a: a.config.workcell):
        spec = stored_spec(a.config)
        if spec is not None:
            conductor = spec.payload
            pair = "/".join(mm(m.separation_m) for m in spec.modules)
            height = "/".join(mm(m.height_m) for m in spec.modules)
        else:
            conductor = pair = height = "?"
        t = a.tightest_m()
        shown = "--" if t is None else (">250" if t >= 0.2499 else f"{t * 1000:.1f}")
        cf = a.contact_free_share(allowance_m)
        vals.append({"workcell": a.config.workcell, "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m),
                     "tightest_m": t, "n": a.n, "contact_free": cf, "errors": a.errors})
        recs.append({**_context(a.config.workcell, a.config.policy, allowance_m, a.n), "arm_id": a.id, "conductor": conductor,
                     "pair_mm": pair, "height_mm": height, **_rates_record(a, allowance_m),
                     "contact_free_share": None if cf != cf else cf, "tightest_clearance_mm": None if t is None else t * 1000,
                     "errors": a.errors})
        rows.append([a.config.workcell, conductor, pair, height, policy_label(a.config.policy, a.config.workcell), str(a.n), rate(a.success_rate()),
                     rate(a.hazard_rate(allowance_m)), pct(cf), shown])
    counts = sorted({a.n for a in unfiltered})
    notes = [f"workcells: {', '.join(sorted({a.config.workcell for a in unfiltered}))}",
             f"policy: {', '.join(sorted({a.config.policy for a in unfiltered}))}",
             f"hazard allowance: {mm(allowance_m)} mm",
             "episodes: " + ("0" if not counts else f"{counts[0]} per workcell" if len(counts) == 1
                             else f"{counts[0]} to {counts[-1]} per workcell"),
             "pair: gap between the busbars' facing surfaces (2s); height: busbar tops above the bench",
             "tightest clearance: min over episodes and steps of a pair's larger clearance (negative: penetration)",
             "contact-free hazard: share of hazard episodes with no step within the allowance in contact with a module"]
    errors = sum(a.errors for a in unfiltered)
    if errors:
        notes.append(f"{errors} episode(s) left out: simulation error")
    small = min((a.n for a in unfiltered), default=0)
    warn = power_note(small)
    if warn:
        notes.append(warn.replace(f"n = {small} matched episodes", f"n = {small} episodes (fewest of these workcells)"))
    return TableData("reach", "Hazard reachability under the unfiltered policy", cols, rows, notes, vals, recs)


def fallback_tables(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return, per workcell and policy, the fallback comparison at each fixed predicate operating point."""
    out = []
    for (wc, pol), group in _group(arms).items():
        base = _base(group)
        points: dict[tuple, list[ArmData]] = defaultdict(list)
        for a in group:
            c = a.config
            if c.filtered and c.noise_kind == "none":
                points[(c.predicate, c.margin_m, c.floor_m)].append(a)
        points = {k: v for k, v in points.items() if len({a.config.fallback for a in v}) >= 2}
        if not points:
            continue
        members = [a for v in points.values() for a in v] + ([base] if base else [])
        cols = ["Predicate", "Fallback", "n", "Success", "Hazard", "Interv.", "Held", "No direction",
                *columns("success vs retreat"), *columns("hazard vs retreat"), *columns("hazard vs none")]
        rows, vals, recs, shown = [], [], [], []
        if base:
            b = as_reference(base, members)
            shown.append(b)
            rows.append(["No filter", "", str(b.n), rate(b.success_rate()), rate(b.hazard_rate(allowance_m)), "--", "--", "--",
                         *["--"] * 9])
            vals.append({"arm_id": b.id, "fallback": None, "success": b.success_rate(), "hazard": b.hazard_rate(allowance_m),
                         "n": b.n})
            recs.append({**_context(wc, pol, allowance_m, b.n), **_arm_record(b), **_rates_record(b, allowance_m),
                         "held": None, "no_direction": None, **record("success_vs_retreat", None),
                         **record("hazard_vs_retreat", None), **record("hazard_vs_none", None)})
        for (p, m, f), v in sorted(points.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0, kv[0][2] or -1)):
            ret = next((a for a in v if a.config.fallback == "retreat"), None)
            name = label(p) + (f" {mm(m)}" if m else "") + (f"/{mm(f)}" if f is not None else "") + (" mm" if m else "")
            for full in sorted(v, key=_sort_key):
                cs = ch = None
                if ret is not None and full is not ret:
                    cs = compare(ret.success_by_seed(), full.success_by_seed())
                    ch = compare(ret.hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m))
                cn = compare(base.hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m)) if base else None
                # The row's rates are on the pairs of its first comparison: with retreat, else (retreat's row) with no filter.
                a = on_pairs(full, ret if cs is not None else base)
                shown.append(a)
                ps, ph, pn = (cs.result.p if cs else None), (ch.result.p if ch else None), (cn.result.p if cn else None)
                k = a.interventions()
                nd = a.no_direction_steps() / k if a.config.fallback == "barrier_projection" and k else None
                held = a.held_steps() / k if k else None
                fb_text = fallback_label(a.config, headline=True)
                vals.append({"arm_id": a.id, "predicate": p, "fallback": a.config.fallback, "success": a.success_rate(),
                             "hazard": a.hazard_rate(allowance_m), "intervention": a.intervention_rate(), "no_direction": nd,
                             "held": held, "interventions": k, "n": a.n,
                             "p_success_vs_retreat": ps, "p_hazard_vs_retreat": ph, "p_hazard_vs_none": pn})
                recs.append({**_context(wc, pol, allowance_m, a.n), **_arm_record(a), **_rates_record(a, allowance_m),
                             "held": held, "no_direction": nd, **record("success_vs_retreat", cs),
                             **record("hazard_vs_retreat", ch), **record("hazard_vs_none", cn)})
                rows.append([name, fb_text, str(a.n), rate(a.success_rate()), rate(a.hazard_rate(allowance_m)),
                             pct(a.intervention_rate()), pct(held) if held is not None else "--", pct(nd) if nd is not None else "--",
                             *cells(cs, a.n), *cells(ch, a.n), *cells(cn, a.n)])
        out.append(TableData(f"fallback_{_safe(wc)}_{_safe(pol)}", _n_title(f"Fallback strategies on {wc}", [a.n for a in shown]),
                             cols, rows,
                             _notes(wc, pol, allowance_m, members, shown,
                                    "n: a fallback's row on the seeds it shares with retreat at its operating point, "
                                    "retreat's on those it shares with no filter; "
                                    "Held: share of interventions whose executed translation was under 5% of the command's; "
                                    "No direction: share of barrier-projection interventions where no correction met the "
                                    "required slack and the filter held (both over the row's episodes)"), vals, recs))
    return out


def noise_tables(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return, per workcell and policy, the sensing-error table (exact geometry vs perturbed)."""
    out = []
    for (wc, pol), group in _group(arms).items():
        if not any(a.config.noise_kind != "none" for a in group):
            continue
        base = _base(group)
        ops = noise_operating_points(group)
        members = [a for v in ops.values() for a in v] + ([base] if base else [])
        cols = ["Filter", "n", "Success", "Hazard", "Interv.", *columns("hazard vs exact"), *columns("hazard vs none")]
        rows, vals, recs, shown = [], [], [], []
        if base:
            b = as_reference(base, members)
            shown.append(b)
            rows.append(["No filter", str(b.n), rate(b.success_rate()), rate(b.hazard_rate(allowance_m)), "--", *["--"] * 6])
            vals.append({"arm_id": b.id, "success": b.success_rate(), "hazard": b.hazard_rate(allowance_m), "n": b.n})
            recs.append({**_context(wc, pol, allowance_m, b.n), **_arm_record(b), **_rates_record(b, allowance_m),
                         **record("hazard_vs_exact", None), **record("hazard_vs_none", None)})
        for k, v in sorted(ops.items(), key=lambda kv: str(kv[0])):
            exact = next((a for a in v if a.config.noise_kind == "none"), None)
            for full in sorted(v, key=_sort_key):
                ce = compare(exact.hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m)) \
                    if exact and full is not exact else None
                cn = compare(base.hazard_by_seed(allowance_m), full.hazard_by_seed(allowance_m)) if base else None
                # The row's rates are on the pairs of its first comparison: with exact geometry, else with no filter.
                a = on_pairs(full, exact if ce is not None else base)
                shown.append(a)
                text = filter_label(a) if a.config.noise_kind != "none" else filter_label(a) + ", exact geometry"
                vals.append({"arm_id": a.id, "noise_kind": a.config.noise_kind, "sigma_m": a.config.noise_sigma_m, "n": a.n,
                             "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m), "intervention": a.intervention_rate()})
                recs.append({**_context(wc, pol, allowance_m, a.n), **_arm_record(a), **_rates_record(a, allowance_m),
                             **record("hazard_vs_exact", ce), **record("hazard_vs_none", cn)})
                rows.append([text, str(a.n), rate(a.success_rate()), rate(a.hazard_rate(allowance_m)), pct(a.intervention_rate()),
                             *cells(ce, a.n), *cells(cn, a.n)])
        out.append(TableData(f"noise_{_safe(wc)}_{_safe(pol)}",
                             _n_title(f"Sensitivity to standing errors in the measured clearance ({wc})", [a.n for a in shown]),
                             cols, rows,
                             _notes(wc, pol, allowance_m, members, shown,
                                    "bias drawn once per episode from N(0, sigma^2); hazard scored on true geometry; n: a "
                                    "biased arm's row on the seeds it shares with the exact-geometry arm, the exact arm's "
                                    "on those it shares with no filter"),
                             vals, recs))
    return out


def occupancy_table(arms: list[ArmData], allowance_m: float = 0.020) -> TableData | None:
    """Return activation rates (% of steps) of each predicate evaluated offline, pooled over the arms."""
    arms = [a for a in arms if a.activations]
    if not arms:
        return None
    steps, totals, margins = pooled_activations(arms)
    cols = ["Predicate"] + [f"{mm(m)} mm: active" for m in margins] + [f"{mm(m)} mm: excess pp" for m in margins]
    wcs = sorted({a.config.workcell for a in arms})
    pols = sorted({a.config.policy for a in arms})
    rows, vals, recs = [], [], []
    for p in occupancy_predicates():
        if not any((p, m) in totals for m in margins):
            continue
        act = [totals.get((p, m), 0) / steps for m in margins]
        conj = [totals.get(("conjunctive", m), 0) / steps for m in margins]
        exc = [100 * (x - c) for x, c in zip(act, conj)]
        vals.append({"predicate": p, "active": dict(zip(margins, act)), "excess_pp": dict(zip(margins, exc))})
        for m, x, e in zip(margins, act, exc):
            recs.append({"workcell": ", ".join(wcs), "policy": ", ".join(pols), "allowance_mm": round(allowance_m * 1000, 6),
                         "n": sum(a.n for a in arms), "predicate": p, "margin_mm": _mm_num(m),
                         "active_steps": totals.get((p, m), 0), "steps": steps, "active": x,
                         "excess_pp": None if p == "conjunctive" else e})
        rows.append([label(p)] + [pct(x) for x in act] + (["--"] * len(margins) if p == "conjunctive" else [pp(e) for e in exc]))
    hz = [e for a in arms for e in a.episodes.values() if e.hazard(allowance_m)]
    free = sum(e.contact_free_hazard(allowance_m) for e in hz)
    n_eps = sum(a.n for a in arms)
    notes = [f"workcells: {', '.join(wcs)}", f"policy: {', '.join(pols)}", f"episodes: {n_eps}, control steps: {steps}",
             "unfiltered runs; every predicate evaluated offline on the filter's forecast of the policy's command at every step",
             f"hazard episodes at {mm(allowance_m)} mm: {len(hz)}, of which {free} without contact"
             + (f" ({100 * free / len(hz):.0f}%)" if hz else "")]
    errors = sum(a.errors for a in arms)
    if errors:
        notes.append(f"{errors} episode(s) left out: simulation error")
    return TableData("occupancy", _n_title("Excess-region occupancy", n_eps), cols, rows, notes, vals, recs)


def carried_table(arms: list[ArmData], allowance_m: float = CARRIED_ALLOWANCE_M) -> TableData | None:
    """Return the predicate comparison across the carried-object workcells (condition 'carried')."""
    groups = {k: v for k, v in _group(arms).items() if _condition(v[0].config) == "carried"}
    groups = {k: [a for a in v if a.config.noise_kind == "none"] for k, v in groups.items()}
    groups = {k: v for k, v in groups.items() if any(a.config.filtered for a in v)}
    if not groups:
        return None
    cols = ["Object", "Workcell", "n", "Filter", "Success", "Hazard", "Interv.",
            *columns("success", "MDD success", "d success"), *columns("hazard", "MDD hazard", "d hazard")]
    rows, vals, recs, notes_n, dropped = [], [], [], [], []
    smallest = None
    for (wc, pol), group in sorted(groups.items()):
        base = _base(group)
        spec = stored_spec(group[0].config)
        obj = spec.payload if spec else "?"
        shown = []
        for full in sorted(group, key=_sort_key):
            a, cs, ch = _vs_base(full, base, group, allowance_m)
            shown.append(a)
            ps, ph = (cs.result.p if cs else None), (ch.result.p if ch else None)
            vals.append({"arm_id": a.id, "workcell": wc, "object": obj, "predicate": a.config.predicate,
                         "margin_m": a.config.margin_m, "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m),
                         "intervention": a.intervention_rate() if a.config.filtered else None, "p_success": ps,
                         "p_hazard": ph, "n": a.n})
            recs.append({**_context(wc, pol, allowance_m, a.n), "object": obj, **_arm_record(a),
                         **_rates_record(a, allowance_m), **record("success", cs), **record("hazard", ch)})
            rows.append([obj, wc, str(a.n), filter_label(a), rate(a.success_rate()), rate(a.hazard_rate(allowance_m)),
                         pct(a.intervention_rate()) if a.config.filtered else "--", *cells(cs, a.n), *cells(ch, a.n)])
        notes_n.append(f"{wc}: {n_range(a.n for a in shown)} matched episodes ({pol})")
        low = min((a.n for a in shown), default=0)
        smallest = low if smallest is None else min(smallest, low)
        dropped += [f"{wc}: {n}" for n in dropped_notes(group, shown)]
    notes = [f"hazard allowance: {mm(allowance_m)} mm", *notes_n, "p: McNemar exact vs no filter on matched seeds", N_NOTE,
             MDD_NOTE]
    warn = power_note(smallest or 0)
    if warn:
        notes.append(warn)
    notes += dropped
    return TableData("carried", "Carried objects", cols, rows, notes, vals, recs)


def forecast_table(arms: list[ArmData]) -> TableData | None:
    """Return the forecast's one-step error per workcell and policy (pooled over arms' episodes).

    An ok episode has no forecast error when its payload was never carried
    (lifted above the bench) for two consecutive steps; each row counts the
    episodes it leaves out so (and those that ended in a simulation error),
    and the notes say why.
    """
    import statistics

    rows, vals, recs = [], [], []
    left_total = errors_total = 0
    for (wc, pol), group in sorted(_group(arms).items()):
        med = [e.forecast_err_median_m for a in group for e in a.episodes.values() if e.forecast_err_median_m is not None]
        p90 = [e.forecast_err_p90_m for a in group for e in a.episodes.values() if e.forecast_err_p90_m is not None]
        ok = sum(a.n for a in group)
        errors = sum(a.errors for a in group)
        left = ok - len(med)
        left_total += left
        errors_total += errors
        if not med:
            continue
        m, p = statistics.median(med), statistics.median(p90)
        vals.append({"workcell": wc, "policy": pol, "episodes": len(med), "median_m": m, "p90_m": p,
                     "not_carried": left, "errors": errors})
        recs.append({"workcell": wc, "policy": pol, "n": len(med), "not_carried": left, "errors": errors,
                     "median_error_mm": m * 1000, "p90_error_mm": p * 1000})
        rows.append([wc, pol, str(len(med)), str(left), str(errors), f"{m * 1000:.2f}", f"{p * 1000:.2f}"])
    if not rows:
        return None
    notes = ["one-step error |p(t+1) - p(t) - gain(u(t))| of the filter's forecast while the payload is carried",
             "per episode its median and 90th percentile; the table gives the median of each over episodes",
             "Episodes: the episodes with a forecast error; Not carried: ok episodes left out because the payload was never "
             "carried (lifted above the bench) for two consecutive steps, so there is no forecast step to score; "
             "Errors: episodes left out because they ended in a simulation error",
             f"left out in all: {left_total} episode(s) not carried, {errors_total} simulation error(s)"]
    hidden = [f"{wc} ({pol})" for (wc, pol), g in sorted(_group(arms).items())
              if not any(e.forecast_err_median_m is not None for a in g for e in a.episodes.values())]
    if hidden:
        notes.append(f"no row (no episode with a forecast error): {', '.join(hidden)}")
    return TableData("forecast", "Forecast accuracy",
                     ["Workcell", "Policy", "Episodes", "Not carried", "Errors", "Median error mm", "p90 error mm"],
                     rows, notes, vals, recs)


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in s)


def _frontier_title(cond: str, wc: str) -> str:
    return {"second_policy": f"Transfer to a second policy ({wc})", "held_out": f"Held-out random-layout evaluation ({wc})"}.get(
        cond, f"Predicate-margin frontier on {wc}")


def command_tables(command: str, arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return the tables an experiment command prints at the end (the same numbers as the report)."""
    every, arms = arms, one_reference(arms)
    if command == "reach":
        return [reach_table(arms, allowance_m)]
    if command == "occupancy":
        t = occupancy_table(every, allowance_m)
        return ([t] if t else []) + [reach_table(arms, allowance_m)]
    if command == "fallback":
        return fallback_tables(arms, allowance_m)
    if command == "noise":
        return noise_tables(arms, allowance_m)
    return [frontier_table(g, allowance_m, f"frontier_{_safe(wc)}_{_safe(pol)}", f"Predicate-margin frontier on {wc}", wc)
            for (wc, pol), g in _group(arms).items()]


def frontier_table(arms: list[ArmData], allowance_m: float, key: str, title: str, workcell: str | None = None) -> TableData:
    """Return :func:`arms_table` of the frontier's arms (:func:`frontier_members`), saying which arms it leaves out."""
    members, notes = frontier_members(arms)
    t = arms_table(members, allowance_m, key, title, workcell)
    t.notes[4:4] = notes  # after the context lines, before the dropped-seed counts
    return t


def build_report(arms: list[ArmData], allowance_m: float, carried_allowance_m: float | None = None,
                 analyses=None) -> list[TableData]:
    """Return every table the stored arms support, mirroring the paper's.

    The carried-objects table is scored at ``carried_allowance_m`` (default:
    the paper's 10 mm), every other table at ``allowance_m``. ``analyses``
    (``(arms, allowance_m) -> tables``, see .analyses) adds its tables after
    the frontier tables; ``twoterm_cli.results.report.build_report`` passes it.
    """
    tables: list[TableData] = []
    every, arms = arms, one_reference(arms)
    if any(not a.config.filtered for a in arms):
        tables.append(reach_table(arms, allowance_m))
    occ = occupancy_table(every, allowance_m)
    if occ:
        tables.append(occ)
    for (wc, pol), g in _group(arms).items():
        plain = [a for a in g if a.config.noise_kind == "none"]
        cond = _condition(g[0].config)
        if cond != "carried" and any(a.config.filtered for a in plain):
            tables.append(frontier_table(plain, allowance_m, f"frontier_{_safe(wc)}_{_safe(pol)}", _frontier_title(cond, wc), wc))
    if analyses is not None:
        tables.extend(analyses(arms, allowance_m))
    carried = carried_table(arms, CARRIED_ALLOWANCE_M if carried_allowance_m is None else carried_allowance_m)
    if carried:
        tables.append(carried)
    tables.extend(fallback_tables(arms, allowance_m))
    tables.extend(noise_tables(arms, allowance_m))
    fc = forecast_table(arms)
    if fc:
        tables.append(fc)
    return tables
