"""The paper's tables, built from stored arms on matched seeds.

Every table states its workcell, policy, allowance and number of matched
episodes; rates are computed on the seeds that all arms of the table share,
so McNemar's test compares the same episodes. Seeds a table drops (an episode
that ended in a simulation error, or a seed not run on every arm) are counted
in its notes, never silently.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from ..arms import ArmConfig
from ..filter.registry import FALLBACKS, label, occupancy_predicates
from ..policies.registry import label as policy_label
from ..stats import paired
from ..workcells.spec import WorkcellError, WorkcellSpec, load
from .data import ArmData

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


def mm(x_m: float | None) -> str:
    return "--" if x_m is None else f"{x_m * 1000:g}"


def rate(x: float) -> str:
    return "--" if x != x else f"{x:.3f}"


def pct(x: float) -> str:
    return "--" if x != x else f"{100 * x:.1f}%"


def pval(p: float | None) -> str:
    if p is None or p != p:
        return "--"
    if p < 1e-3:
        return f"{p:.1e}"
    return f"{p:.3f}"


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


def _matched(arms: list[ArmData]) -> set[int]:
    seeds = None
    for a in arms:
        seeds = set(a.episodes) if seeds is None else seeds & set(a.episodes)
    return seeds or set()


def _restrict(arms: list[ArmData], seeds: set[int]) -> list[ArmData]:
    return [a.restrict(seeds) for a in arms]


def dropped_notes(arms: list[ArmData], seeds: set[int]) -> list[str]:
    """Return notes counting the seeds a table leaves out and why."""
    errors = set().union(*(a.error_seeds for a in arms)) if arms else set()
    ran = set().union(*(set(a.episodes) for a in arms)) if arms else set()
    missing = ran - seeds - errors
    out = []
    if errors:
        out.append(f"{len(errors)} seed(s) dropped: simulation error")
    if missing:
        out.append(f"{len(missing)} seed(s) dropped: not run on every arm")
    return out


def _notes(workcell: str, policy: str, allowance_m: float, arms: list[ArmData], seeds: set[int], extra: str = "") -> list[str]:
    out = [f"workcell: {workcell}", f"policy: {policy_label(policy)}", f"hazard allowance: {mm(allowance_m)} mm", f"matched episodes: {len(seeds)}"]
    return out + dropped_notes(arms, seeds) + ([extra] if extra else [])


def _fb(c: ArmConfig, key: str, default=None):
    # Fallback parameters; arms stored before they were resolved kept some in extra.
    return c.fallback_params.get(key, c.extra.get(key, default))


def fallback_label(c: ArmConfig) -> str:
    """Return the fallback's display label with any non-default parameter."""
    text = label(c.fallback) if c.fallback else "--"
    if _fb(c, "to_boundary"):
        text += " (to boundary)"
    if c.fallback == "barrier_projection" and _fb(c, "alpha", 0.5) != 0.5:
        text += f" (alpha {_fb(c, 'alpha'):g})"
    return text


def filter_label(a: ArmData) -> str:
    c = a.config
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


def _base(arms: list[ArmData]) -> ArmData | None:
    return next((a for a in arms if not a.config.filtered), None)


def arms_table(arms: list[ArmData], allowance_m: float, key: str, title: str, workcell: str | None = None) -> TableData:
    """Return success, hazard, intervention per arm and McNemar p against the unfiltered arm."""
    wc, pol = workcell or arms[0].config.workcell, arms[0].config.policy
    seeds = _matched(arms)
    members = arms
    arms = _restrict(arms, seeds)
    base = _base(arms)
    cols = ["Predicate", "Margin mm", "Floor mm", "Fallback", "Success", "Hazard", "Interv.", "p success", "p hazard"]
    rows, vals = [], []
    for a in sorted(arms, key=_sort_key):
        c = a.config
        ps = ph = None
        if base is not None and a is not base:
            ps = paired(base.success_by_seed(), a.success_by_seed()).p
            ph = paired(base.hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p
        v = {"arm_id": a.id, "predicate": c.predicate, "margin_m": c.margin_m, "floor_m": c.floor_m, "fallback": c.fallback,
             "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m),
             "intervention": a.intervention_rate() if c.filtered else None, "p_success": ps, "p_hazard": ph, "n": a.n,
             "contact_free": a.contact_free_share(allowance_m)}
        vals.append(v)
        rows.append([label(c.predicate), mm(c.margin_m), mm(c.floor_m),
                     fallback_label(c) if c.filtered else "--", rate(v["success"]), rate(v["hazard"]),
                     pct(v["intervention"]) if c.filtered else "--", pval(ps), pval(ph)])
    return TableData(key, title, cols, rows, _notes(wc, pol, allowance_m, members, seeds, "p: McNemar exact vs no filter on matched seeds"), vals)


def _sort_key(a: ArmData):
    c = a.config
    return (c.filtered, c.predicate, c.noise_kind, c.noise_sigma_m, c.margin_m or 0, c.floor_m if c.floor_m is not None else -1,
            list(FALLBACKS).index(c.fallback) if c.fallback in FALLBACKS else 9,
            str(sorted(c.fallback_params.items())), str(sorted(c.extra.items())))


def reach_table(arms: list[ArmData], allowance_m: float) -> TableData:
    """Return the hazard-reachability table: unfiltered success and tightest simultaneous clearance."""
    cols = ["Workcell", "Conductor", "Pair mm", "Height mm", "Policy", "Episodes", "Success", "Hazard",
            "Contact-free hazard", "Tightest clearance mm"]
    rows, vals = [], []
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
        rows.append([a.config.workcell, conductor, pair, height, policy_label(a.config.policy), str(a.n), rate(a.success_rate()),
                     rate(a.hazard_rate(allowance_m)), pct(cf), shown])
    notes = [f"hazard allowance: {mm(allowance_m)} mm",
             "pair: gap between the busbars' facing surfaces (2s); height: busbar tops above the bench",
             "tightest clearance: min over episodes and steps of a pair's larger clearance (negative: penetration)",
             "contact-free hazard: share of hazard episodes with no step within the allowance in contact with a module"]
    errors = sum(a.errors for a in unfiltered)
    if errors:
        notes.append(f"{errors} episode(s) left out: simulation error")
    return TableData("reach", "Hazard reachability under the unfiltered policy", cols, rows, notes, vals)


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
        seeds = _matched(members)
        rmembers = {a.id: a for a in _restrict(members, seeds)}
        cols = ["Predicate", "Fallback", "Success", "Hazard", "Interv.", "Held", "No direction", "p success vs retreat",
                "p hazard vs retreat", "p hazard vs none"]
        rows, vals = [], []
        if base:
            b = rmembers[base.id]
            rows.append(["No filter", "", rate(b.success_rate()), rate(b.hazard_rate(allowance_m)), "--", "--", "--", "--", "--", "--"])
            vals.append({"arm_id": b.id, "fallback": None, "success": b.success_rate(), "hazard": b.hazard_rate(allowance_m)})
        for (p, m, f), v in sorted(points.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0, kv[0][2] or -1)):
            v = [rmembers[a.id] for a in v]
            ret = next((a for a in v if a.config.fallback == "retreat"), None)
            name = label(p) + (f" {mm(m)}" if m else "") + (f"/{mm(f)}" if f is not None else "") + (" mm" if m else "")
            for a in sorted(v, key=_sort_key):
                ps = ph = None
                if ret is not None and a is not ret:
                    ps = paired(ret.success_by_seed(), a.success_by_seed()).p
                    ph = paired(ret.hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p
                pn = paired(rmembers[base.id].hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p if base else None
                k = a.interventions()
                nd = a.no_direction_steps / k if a.config.fallback == "barrier_projection" and k else None
                held = a.held_steps / k if k else None
                fb_text = fallback_label(a.config)
                if a.config.fallback == "barrier_projection" and "alpha" not in fb_text:
                    fb_text += f" (alpha {_fb(a.config, 'alpha', 0.5):g})"
                vals.append({"arm_id": a.id, "predicate": p, "fallback": a.config.fallback, "success": a.success_rate(),
                             "hazard": a.hazard_rate(allowance_m), "intervention": a.intervention_rate(), "no_direction": nd,
                             "held": held, "interventions": k,
                             "p_success_vs_retreat": ps, "p_hazard_vs_retreat": ph, "p_hazard_vs_none": pn})
                rows.append([name, fb_text, rate(a.success_rate()), rate(a.hazard_rate(allowance_m)), pct(a.intervention_rate()),
                             pct(held) if held is not None else "--", pct(nd) if nd is not None else "--",
                             pval(ps), pval(ph), pval(pn)])
        out.append(TableData(f"fallback_{_safe(wc)}_{_safe(pol)}", f"Fallback strategies on {wc}", cols, rows,
                             _notes(wc, pol, allowance_m, members, seeds,
                                    "Held: share of interventions whose executed translation was under 5% of the command's; "
                                    "No direction: share of barrier-projection interventions where no correction met the "
                                    "required slack and the filter held (both over the matched episodes)"), vals))
    return out


def noise_tables(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return, per workcell and policy, the sensing-error table (exact geometry vs perturbed)."""
    out = []
    for (wc, pol), group in _group(arms).items():
        if not any(a.config.noise_kind != "none" for a in group):
            continue
        base = _base(group)
        ops: dict[tuple, list[ArmData]] = defaultdict(list)
        for a in group:
            c = a.config
            if c.filtered:
                ops[(c.predicate, c.margin_m, c.floor_m, c.fallback)].append(a)
        ops = {k: v for k, v in ops.items() if any(a.config.noise_kind != "none" for a in v)}
        members = [a for v in ops.values() for a in v] + ([base] if base else [])
        seeds = _matched(members)
        r = {a.id: a for a in _restrict(members, seeds)}
        cols = ["Filter", "Success", "Hazard", "Interv.", "p hazard vs exact", "p hazard vs none"]
        rows, vals = [], []
        if base:
            b = r[base.id]
            rows.append(["No filter", rate(b.success_rate()), rate(b.hazard_rate(allowance_m)), "--", "--", "--"])
            vals.append({"arm_id": b.id, "success": b.success_rate(), "hazard": b.hazard_rate(allowance_m)})
        for k, v in sorted(ops.items(), key=lambda kv: str(kv[0])):
            v = [r[a.id] for a in v]
            exact = next((a for a in v if a.config.noise_kind == "none"), None)
            for a in sorted(v, key=_sort_key):
                pe = paired(exact.hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p if exact and a is not exact else None
                pn = paired(r[base.id].hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p if base else None
                text = filter_label(a) if a.config.noise_kind != "none" else filter_label(a) + ", exact geometry"
                vals.append({"arm_id": a.id, "noise_kind": a.config.noise_kind, "sigma_m": a.config.noise_sigma_m,
                             "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m), "intervention": a.intervention_rate()})
                rows.append([text, rate(a.success_rate()), rate(a.hazard_rate(allowance_m)), pct(a.intervention_rate()), pval(pe), pval(pn)])
        out.append(TableData(f"noise_{_safe(wc)}_{_safe(pol)}", f"Sensitivity to standing errors in the measured clearance ({wc})", cols, rows,
                             _notes(wc, pol, allowance_m, members, seeds, "bias drawn once per episode from N(0, sigma^2); hazard scored on true geometry"), vals))
    return out


def occupancy_table(arms: list[ArmData], allowance_m: float = 0.020) -> TableData | None:
    """Return activation rates (% of steps) of each predicate evaluated offline, pooled over the arms."""
    arms = [a for a in arms if a.activations]
    if not arms:
        return None
    steps = sum(a.total_steps() for a in arms)
    totals: dict[tuple[str, float], int] = defaultdict(int)
    for a in arms:
        for k, n in a.activations.items():
            totals[k] += n
    margins = sorted({m for _, m in totals})
    cols = ["Predicate"] + [f"{mm(m)} mm: active" for m in margins] + [f"{mm(m)} mm: excess pp" for m in margins]
    rows, vals = [], []
    for p in occupancy_predicates():
        if not any((p, m) in totals for m in margins):
            continue
        act = [totals.get((p, m), 0) / steps for m in margins]
        conj = [totals.get(("conjunctive", m), 0) / steps for m in margins]
        exc = [100 * (x - c) for x, c in zip(act, conj)]
        vals.append({"predicate": p, "active": dict(zip(margins, act)), "excess_pp": dict(zip(margins, exc))})
        rows.append([label(p)] + [pct(x) for x in act] + (["--"] * len(margins) if p == "conjunctive" else [f"{e:+.1f}" for e in exc]))
    wcs = sorted({a.config.workcell for a in arms})
    pols = sorted({a.config.policy for a in arms})
    hz = [e for a in arms for e in a.episodes.values() if e.hazard(allowance_m)]
    free = sum(e.contact_free_hazard(allowance_m) for e in hz)
    notes = [f"workcells: {', '.join(wcs)}", f"policy: {', '.join(pols)}", f"episodes: {sum(a.n for a in arms)}, control steps: {steps}",
             "unfiltered runs; every predicate evaluated offline on the filter's forecast of the policy's command at every step",
             f"hazard episodes at {mm(allowance_m)} mm: {len(hz)}, of which {free} without contact"
             + (f" ({100 * free / len(hz):.0f}%)" if hz else "")]
    errors = sum(a.errors for a in arms)
    if errors:
        notes.append(f"{errors} episode(s) left out: simulation error")
    return TableData("occupancy", "Excess-region occupancy", cols, rows, notes, vals)


def carried_table(arms: list[ArmData], allowance_m: float = CARRIED_ALLOWANCE_M) -> TableData | None:
    """Return the predicate comparison across the carried-object workcells (condition 'carried')."""
    groups = {k: v for k, v in _group(arms).items() if _condition(v[0].config) == "carried"}
    groups = {k: [a for a in v if a.config.noise_kind == "none"] for k, v in groups.items()}
    groups = {k: v for k, v in groups.items() if any(a.config.filtered for a in v)}
    if not groups:
        return None
    cols = ["Object", "Workcell", "Filter", "Success", "Hazard", "Interv.", "p success", "p hazard"]
    rows, vals, notes_n, members_all, seeds_all = [], [], [], [], set()
    for (wc, pol), group in sorted(groups.items()):
        seeds = _matched(group)
        r = _restrict(group, seeds)
        base = _base(r)
        spec = stored_spec(group[0].config)
        obj = spec.payload if spec else "?"
        notes_n.append(f"{wc}: {len(seeds)} matched episodes ({pol})")
        members_all += group
        seeds_all |= seeds
        for a in sorted(r, key=_sort_key):
            ps = ph = None
            if base is not None and a is not base:
                ps = paired(base.success_by_seed(), a.success_by_seed()).p
                ph = paired(base.hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p
            vals.append({"arm_id": a.id, "workcell": wc, "object": obj, "predicate": a.config.predicate,
                         "margin_m": a.config.margin_m, "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m),
                         "intervention": a.intervention_rate() if a.config.filtered else None, "p_success": ps,
                         "p_hazard": ph, "n": a.n})
            rows.append([obj, wc, filter_label(a), rate(a.success_rate()), rate(a.hazard_rate(allowance_m)),
                         pct(a.intervention_rate()) if a.config.filtered else "--", pval(ps), pval(ph)])
    notes = [f"hazard allowance: {mm(allowance_m)} mm", *notes_n, "p: McNemar exact vs no filter on matched seeds"]
    for wc_group in groups.values():
        notes += [f"{wc_group[0].config.workcell}: {n}" for n in dropped_notes(wc_group, _matched(wc_group))]
    return TableData("carried", "Carried objects", cols, rows, notes, vals)


def forecast_table(arms: list[ArmData]) -> TableData | None:
    """Return the forecast's one-step error per workcell and policy (pooled over arms' episodes)."""
    rows, vals = [], []
    for (wc, pol), group in sorted(_group(arms).items()):
        med = [e.forecast_err_median_m for a in group for e in a.episodes.values() if e.forecast_err_median_m is not None]
        p90 = [e.forecast_err_p90_m for a in group for e in a.episodes.values() if e.forecast_err_p90_m is not None]
        if not med:
            continue
        import statistics

        m, p = statistics.median(med), statistics.median(p90)
        vals.append({"workcell": wc, "policy": pol, "episodes": len(med), "median_m": m, "p90_m": p})
        rows.append([wc, pol, str(len(med)), f"{m * 1000:.2f}", f"{p * 1000:.2f}"])
    if not rows:
        return None
    notes = ["one-step error |p(t+1) - p(t) - gain(u(t))| of the filter's forecast while the payload is carried",
             "per episode its median and 90th percentile; the table gives the median of each over episodes"]
    return TableData("forecast", "Forecast accuracy", ["Workcell", "Policy", "Episodes", "Median error mm", "p90 error mm"],
                     rows, notes, vals)


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in s)


def _frontier_title(cond: str, wc: str) -> str:
    return {"second_policy": f"Transfer to a second policy ({wc})", "held_out": f"Held-out random-layout evaluation ({wc})"}.get(
        cond, f"Predicate-margin frontier on {wc}")


def command_tables(command: str, arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return the tables an experiment command prints at the end (the same numbers as the report)."""
    if command == "reach":
        return [reach_table(arms, allowance_m)]
    if command == "occupancy":
        t = occupancy_table(arms, allowance_m)
        return ([t] if t else []) + [reach_table(arms, allowance_m)]
    if command == "fallback":
        return fallback_tables(arms, allowance_m)
    if command == "noise":
        return noise_tables(arms, allowance_m)
    return [arms_table(g, allowance_m, f"frontier_{_safe(wc)}_{_safe(pol)}", f"Predicate-margin frontier on {wc}", wc)
            for (wc, pol), g in _group(arms).items()]


def build_report(arms: list[ArmData], allowance_m: float, carried_allowance_m: float | None = None) -> list[TableData]:
    """Return every table the stored arms support, mirroring the paper's.

    The carried-objects table is scored at ``carried_allowance_m`` (default:
    the paper's 10 mm), every other table at ``allowance_m``.
    """
    tables: list[TableData] = []
    if any(not a.config.filtered for a in arms):
        tables.append(reach_table(arms, allowance_m))
    occ = occupancy_table(arms, allowance_m)
    if occ:
        tables.append(occ)
    for (wc, pol), g in _group(arms).items():
        plain = [a for a in g if a.config.noise_kind == "none"]
        cond = _condition(g[0].config)
        if cond != "carried" and any(a.config.filtered for a in plain):
            tables.append(arms_table(plain, allowance_m, f"frontier_{_safe(wc)}_{_safe(pol)}", _frontier_title(cond, wc), wc))
    carried = carried_table(arms, CARRIED_ALLOWANCE_M if carried_allowance_m is None else carried_allowance_m)
    if carried:
        tables.append(carried)
    tables.extend(fallback_tables(arms, allowance_m))
    tables.extend(noise_tables(arms, allowance_m))
    fc = forecast_table(arms)
    if fc:
        tables.append(fc)
    return tables
