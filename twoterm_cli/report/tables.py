"""The paper's tables, built from stored arms on matched seeds.

Every table states its workcell, policy, allowance and number of matched
episodes; rates are computed on the seeds that all arms of the table share,
so McNemar's test compares the same episodes.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from ..stats import paired
from ..workcells.spec import WorkcellError, load
from .data import ArmData

PREDICATE_LABELS = {
    "conjunctive": "Conjunctive", "two_site": "Two-site", "composite": "Composite", "single_terminal": "Single-terminal",
    "midpoint": "Midpoint keep-out", "gap_box": "Gap box", "contact": "Contact monitor", "none": "No filter",
}
FALLBACK_LABELS = {"hold": "holding", "retreat": "retreat", "sampled_search": "sampled search", "barrier_projection": "barrier projection"}
FALLBACK_ORDER = ("hold", "retreat", "barrier_projection", "sampled_search")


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


def _matched(arms: list[ArmData]) -> set[int]:
    seeds = None
    for a in arms:
        seeds = set(a.episodes) if seeds is None else seeds & set(a.episodes)
    return seeds or set()


def _restrict(arms: list[ArmData], seeds: set[int]) -> list[ArmData]:
    return [ArmData(a.id, a.config, {s: e for s, e in a.episodes.items() if s in seeds}, a.errors, a.no_direction_steps,
                    a.held_steps, a.activations) for a in arms]


def _notes(workcell: str, policy: str, allowance_m: float, n: int, extra: str = "") -> list[str]:
    out = [f"workcell: {workcell}", f"policy: {policy}", f"hazard allowance: {mm(allowance_m)} mm", f"matched episodes: {n}"]
    return out + ([extra] if extra else [])


def filter_label(a: ArmData) -> str:
    c = a.config
    if not c.filtered:
        return "No filter"
    label = PREDICATE_LABELS.get(c.predicate, c.predicate)
    if c.margin_m is not None:
        label += f", {mm(c.margin_m)}" + (f" and {mm(c.floor_m)}" if c.floor_m is not None else "") + " mm"
    label += f", {FALLBACK_LABELS.get(c.fallback, c.fallback)}"
    if c.extra.get("alpha") not in (None, 0.5):
        label += f" (alpha {c.extra['alpha']:g})"
    if c.extra.get("to_boundary"):
        label += " (to boundary)"
    if c.noise_kind != "none":
        label += f", {c.noise_kind} {mm(c.noise_sigma_m)} mm"
    return label


def _group(arms: list[ArmData]) -> dict[tuple[str, str], list[ArmData]]:
    g: dict[tuple[str, str], list[ArmData]] = defaultdict(list)
    for a in arms:
        g[(a.config.workcell, a.config.policy)].append(a)
    return dict(g)


def _base(arms: list[ArmData]) -> ArmData | None:
    return next((a for a in arms if not a.config.filtered), None)


def arms_table(arms: list[ArmData], allowance_m: float, key: str, title: str) -> TableData:
    """Return success, hazard, intervention per arm and McNemar p against the unfiltered arm."""
    wc, pol = arms[0].config.workcell, arms[0].config.policy
    seeds = _matched(arms)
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
             "intervention": a.intervention_rate() if c.filtered else None, "p_success": ps, "p_hazard": ph, "n": a.n}
        vals.append(v)
        rows.append([PREDICATE_LABELS.get(c.predicate, c.predicate), mm(c.margin_m), mm(c.floor_m),
                     FALLBACK_LABELS.get(c.fallback, c.fallback or "--"), rate(v["success"]), rate(v["hazard"]),
                     pct(v["intervention"]) if c.filtered else "--", pval(ps), pval(ph)])
    return TableData(key, title, cols, rows, _notes(wc, pol, allowance_m, len(seeds), "p: McNemar exact vs no filter on matched seeds"), vals)


def _sort_key(a: ArmData):
    c = a.config
    return (c.filtered, c.predicate, c.noise_kind, c.noise_sigma_m, c.margin_m or 0, c.floor_m if c.floor_m is not None else -1,
            FALLBACK_ORDER.index(c.fallback) if c.fallback in FALLBACK_ORDER else 9, str(sorted(c.extra.items())))


def reach_table(arms: list[ArmData], allowance_m: float) -> TableData:
    """Return the hazard-reachability table: unfiltered success and tightest simultaneous clearance."""
    cols = ["Workcell", "Conductor", "Pair mm", "Height mm", "Policy", "Episodes", "Success", "Hazard", "Tightest clearance mm"]
    rows, vals = [], []
    for a in sorted((a for a in arms if not a.config.filtered), key=lambda a: a.config.workcell):
        try:
            spec = load(a.config.workcell)
            conductor = spec.payload
            pair = "/".join(mm(m.separation_m) for m in spec.modules)
            height = "/".join(mm(m.height_m) for m in spec.modules)
        except WorkcellError:
            conductor = pair = height = "?"
        t = a.tightest_m()
        shown = "--" if t is None else (">250" if t >= 0.2499 else f"{t * 1000:.1f}")
        vals.append({"workcell": a.config.workcell, "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m), "tightest_m": t, "n": a.n})
        rows.append([a.config.workcell, conductor, pair, height, a.config.policy, str(a.n), rate(a.success_rate()),
                     rate(a.hazard_rate(allowance_m)), shown])
    notes = [f"hazard allowance: {mm(allowance_m)} mm", "tightest clearance: min over episodes and steps of a pair's larger clearance (negative: penetration)"]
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
        cols = ["Predicate", "Fallback", "Success", "Hazard", "Interv.", "No direction", "p success vs retreat", "p hazard vs retreat", "p hazard vs none"]
        rows, vals = [], []
        if base:
            b = rmembers[base.id]
            rows.append(["No filter", "", rate(b.success_rate()), rate(b.hazard_rate(allowance_m)), "--", "--", "--", "--", "--"])
            vals.append({"arm_id": b.id, "fallback": None, "success": b.success_rate(), "hazard": b.hazard_rate(allowance_m)})
        for (p, m, f), v in sorted(points.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0, kv[0][2] or -1)):
            v = [rmembers[a.id] for a in v]
            ret = next((a for a in v if a.config.fallback == "retreat" and not a.config.extra.get("to_boundary")), None)
            name = PREDICATE_LABELS.get(p, p) + (f" {mm(m)}" if m else "") + (f"/{mm(f)}" if f is not None else "") + (" mm" if m else "")
            for a in sorted(v, key=_sort_key):
                ps = ph = None
                if ret is not None and a is not ret:
                    ps = paired(ret.success_by_seed(), a.success_by_seed()).p
                    ph = paired(ret.hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p
                pn = paired(rmembers[base.id].hazard_by_seed(allowance_m), a.hazard_by_seed(allowance_m)).p if base else None
                nd = a.no_direction_steps / a.interventions() if a.config.fallback == "barrier_projection" and a.interventions() else None
                label = FALLBACK_LABELS.get(a.config.fallback, a.config.fallback)
                if a.config.extra.get("to_boundary"):
                    label += " (to boundary)"
                if a.config.fallback == "barrier_projection":
                    label += f" (alpha {a.config.extra.get('alpha', 0.5):g})"
                vals.append({"arm_id": a.id, "predicate": p, "fallback": a.config.fallback, "success": a.success_rate(),
                             "hazard": a.hazard_rate(allowance_m), "intervention": a.intervention_rate(), "no_direction": nd,
                             "p_success_vs_retreat": ps, "p_hazard_vs_retreat": ph, "p_hazard_vs_none": pn})
                rows.append([name, label, rate(a.success_rate()), rate(a.hazard_rate(allowance_m)), pct(a.intervention_rate()),
                             pct(nd) if nd is not None else "--", pval(ps), pval(ph), pval(pn)])
        out.append(TableData(f"fallback_{wc}_{_safe(pol)}", f"Fallback strategies on {wc}", cols, rows,
                             _notes(wc, pol, allowance_m, len(seeds), "No direction: share of barrier-projection interventions where no correction met the required slack and the filter held"), vals))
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
                label = filter_label(a) if a.config.noise_kind != "none" else filter_label(a) + ", exact geometry"
                vals.append({"arm_id": a.id, "noise_kind": a.config.noise_kind, "sigma_m": a.config.noise_sigma_m,
                             "success": a.success_rate(), "hazard": a.hazard_rate(allowance_m), "intervention": a.intervention_rate()})
                rows.append([label, rate(a.success_rate()), rate(a.hazard_rate(allowance_m)), pct(a.intervention_rate()), pval(pe), pval(pn)])
        out.append(TableData(f"noise_{wc}_{_safe(pol)}", f"Sensitivity to standing errors in the measured clearance ({wc})", cols, rows,
                             _notes(wc, pol, allowance_m, len(seeds), "bias drawn once per episode from N(0, sigma^2); hazard scored on true geometry"), vals))
    return out


def occupancy_table(arms: list[ArmData]) -> TableData | None:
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
    order = ("conjunctive", "single_terminal", "two_site", "midpoint", "gap_box")
    cols = ["Predicate"] + [f"{mm(m)} mm: active" for m in margins] + [f"{mm(m)} mm: excess pp" for m in margins]
    rows, vals = [], []
    for p in order:
        if not any((p, m) in totals for m in margins):
            continue
        act = [totals.get((p, m), 0) / steps for m in margins]
        conj = [totals.get(("conjunctive", m), 0) / steps for m in margins]
        exc = [100 * (x - c) for x, c in zip(act, conj)]
        vals.append({"predicate": p, "active": dict(zip(margins, act)), "excess_pp": dict(zip(margins, exc))})
        rows.append([PREDICATE_LABELS.get(p, p)] + [pct(x) for x in act] + (["--"] * len(margins) if p == "conjunctive" else [f"{e:+.1f}" for e in exc]))
    wcs = sorted({a.config.workcell for a in arms})
    pols = sorted({a.config.policy for a in arms})
    notes = [f"workcells: {', '.join(wcs)}", f"policy: {', '.join(pols)}", f"episodes: {sum(a.n for a in arms)}, control steps: {steps}",
             "unfiltered runs; every predicate evaluated offline on the filter's forecast of the policy's command at every step"]
    return TableData("occupancy", "Excess-region occupancy", cols, rows, notes, vals)


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in s)


def command_tables(command: str, arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return the tables an experiment command prints at the end (the same numbers as the report)."""
    if command == "reach":
        return [reach_table(arms, allowance_m)]
    if command == "occupancy":
        t = occupancy_table(arms)
        return ([t] if t else []) + [reach_table(arms, allowance_m)]
    if command == "fallback":
        return fallback_tables(arms, allowance_m)
    if command == "noise":
        return noise_tables(arms, allowance_m)
    return [arms_table(g, allowance_m, f"frontier_{wc}_{_safe(pol)}", f"Predicate-margin frontier on {wc}") for (wc, pol), g in _group(arms).items()]


def build_report(arms: list[ArmData], allowance_m: float) -> list[TableData]:
    """Return every table the stored arms support, mirroring the paper's."""
    tables: list[TableData] = []
    if any(not a.config.filtered for a in arms):
        tables.append(reach_table(arms, allowance_m))
    occ = occupancy_table(arms)
    if occ:
        tables.append(occ)
    for (wc, pol), g in _group(arms).items():
        plain = [a for a in g if a.config.noise_kind == "none"]
        if any(a.config.filtered for a in plain):
            try:
                cond = load(wc).condition
            except WorkcellError:
                cond = "custom"
            title = {"second_policy": f"Transfer to a second policy ({wc})", "held_out": f"Held-out random-layout evaluation ({wc})"}.get(
                cond, f"Predicate-margin frontier on {wc}")
            tables.append(arms_table(plain, allowance_m, f"frontier_{_safe(wc)}_{_safe(pol)}", title))
    tables.extend(fallback_tables(arms, allowance_m))
    tables.extend(noise_tables(arms, allowance_m))
    return tables
