"""From a table to the episodes behind it: the report's per-arm episode tables and their embedded clearance traces.

For every arm the page gets a collapsed table of its episodes (seed,
success, hazard at the allowance, tightest simultaneous clearance,
interventions) and, for each episode that is hazardous or *discordant*
(its hazard or success differs from the arm's comparison reference on the
same seed), a link to that episode's clearance trace drawn inline as SVG
from the stored step rows. The reference is the arm the tables compare it
with: the unfiltered arm of its workcell and policy (tables.one_reference,
tables._base), so a discordant episode here is one of the pairs behind the
table's b/c counts.

The page stays bounded: at most ``cap`` traces per arm (discordant
episodes first, then the other hazardous ones, tightest first); each arm's
table says how many linked episodes it left without a trace. A trace is
drawn from at most ``TRACE_POINTS`` samples (the minimum of each bucket of
steps, so the tightest dip is never smoothed away) with integer
coordinates, a few kilobytes each.
"""

from __future__ import annotations

import html
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from sqlalchemy import select

from ...policies.registry import label as policy_label
from ...store import Episode, Step, StepClearance, Store
from .data import ArmData
from .tables import CARRIED_ALLOWANCE_M, _base, _condition, _group, filter_label, one_reference

#: Traces embedded per arm by default; the rest of its linked episodes are counted, not drawn.
TRACE_CAP = 20
#: Samples per trace line: longer episodes are reduced to the minimum of each bucket of steps.
TRACE_POINTS = 120
#: Arms per query of their episode ids.
_CHUNK = 400
#: Control steps whose rows one query fetches and holds (at most 64 episodes): 20,000 steps on 3 modules are some
#: 120,000 clearance rows, about 25 MB as Python tuples, so memory stays flat however many traces a study draws.
_STEP_BUDGET = 20_000
_BATCH_EPISODES = 64

# The trace's drawing box (SVG user units): clearance panel above, the interventions on their own strip below.
_W, _H = 600, 150
_X0, _X1 = 46, 592
_Y0, _Y1 = 8, 104
_S0, _S1 = 114, 124


@dataclass(frozen=True)
class EpisodeRow:
    """One episode of an arm as its table shows it; ``ref_*`` the reference arm's outcome on the same seed (None: none)."""

    seed: int
    status: str  # ok | error
    success: bool | None = None
    hazard: bool | None = None
    tightest_m: float | None = None
    interventions: int | None = None
    steps: int | None = None
    ref_hazard: bool | None = None
    ref_success: bool | None = None

    @property
    def discordant_hazard(self) -> bool:
        return self.status == "ok" and self.ref_hazard is not None and self.ref_hazard != self.hazard

    @property
    def discordant_success(self) -> bool:
        return self.status == "ok" and self.ref_success is not None and self.ref_success != self.success

    @property
    def discordant(self) -> bool:
        return self.discordant_hazard or self.discordant_success

    @property
    def linked(self) -> bool:
        """Whether the episode explains the arm's score: hazardous, or discordant with the reference."""
        return self.status == "ok" and (bool(self.hazard) or self.discordant)


@dataclass
class ArmEpisodes:
    """One arm's episode table: its rows (seed order), its reference arm, and the seeds whose trace is embedded."""

    arm: ArmData
    allowance_m: float
    reference: ArmData | None
    rows: list[EpisodeRow]
    traced: list[int] = field(default_factory=list)  # seeds with an embedded trace, in the order chosen
    traces: dict[int, str] = field(default_factory=dict)  # seed -> inline SVG

    @property
    def linked(self) -> list[EpisodeRow]:
        return [r for r in self.rows if r.linked]

    @property
    def left_out(self) -> int:
        """Linked episodes without an embedded trace (beyond the cap)."""
        return len(self.linked) - len(self.traced)


@dataclass
class EpisodeDrill:
    """Every arm's episode table, ready for the report page (:meth:`to_html`)."""

    arms: list[ArmEpisodes]
    cap: int

    def anchor(self, arm_id: int, seed: int) -> str:
        return f"trace-{arm_id}-{seed}"

    def to_html(self) -> str:
        """Return the page section: one collapsed ``<details>`` per arm, with its table and its traces."""
        if not self.arms:
            return ""
        parts = ['<section id="episodes"><h2>Episodes behind the tables</h2>',
                 "<p>Every arm's episodes, one row each, over all its stored episodes (each comparison in the tables "
                 "above uses the seeds its two arms share, so their rates can differ). <b>Hazard</b>: the tightest simultaneous "
                 "clearance (the larger of a pair's two terminal clearances, smallest over steps and pairs) within the "
                 "allowance. <b>vs reference</b>: where the episode's hazard or success differs from the arm the "
                 "tables compare it with (the unfiltered arm of its workcell and policy) on the same seed: these are "
                 "the discordant pairs behind McNemar's b/c. A linked seed opens the episode's clearance trace: the "
                 "pair's simultaneous clearance (wide grey band), its two terminals (blue: terminal 0, orange: "
                 "terminal 1) of the module that came closest, the reference's pair on the same seed (dark, "
                 "dashed), the allowance (red line) with the hazard steps shaded, and on their own strip below "
                 f"the steps where the filter intervened. At most {self.cap} traces per arm, discordant episodes "
                 "first, then hazardous ones, tightest first; each arm says how many it left out.</p>"]
        for ae in self.arms:
            parts.append(self._arm_html(ae))
        parts.append("</section>")
        return "\n".join(parts)

    def _arm_html(self, ae: ArmEpisodes) -> str:
        e = html.escape
        a, c = ae.arm, ae.arm.config
        ok = [r for r in ae.rows if r.status == "ok"]
        n = len(ok)
        hz = sum(bool(r.hazard) for r in ok)
        su = sum(bool(r.success) for r in ok)
        amm = f"{ae.allowance_m * 1000:g}"
        ref = ae.reference
        head = (f"arm {a.id}: {filter_label(a)} on {c.workcell} ({policy_label(c.policy)}): {n} episodes"
                + (f", {len(ae.rows) - n} simulation errors" if len(ae.rows) > n else "")
                + (f"; success {su / n:.3f}, hazard {hz / n:.3f} at {amm} mm" if n else ""))
        disc = sum(r.discordant for r in ok)
        tail = (f"; {hz} hazardous" + (f", {disc} discordant vs arm {ref.id}" if ref is not None else "")
                + f"; {len(ae.traced)} trace{'' if len(ae.traced) == 1 else 's'}" + (f", {ae.left_out} linked episodes left without one (cap {self.cap})"
                                                  if ae.left_out else ""))
        ref_head = f"vs reference (arm {ref.id})" if ref is not None else "vs reference"
        rows = []
        traced = set(ae.traced)
        for r in ae.rows:
            if r.status != "ok":
                rows.append(f"<tr><td>{r.seed}</td><td colspan=\"6\">simulation error (left out of every table)</td></tr>")
                continue
            seed = (f'<a href="#{self.anchor(a.id, r.seed)}">{r.seed}</a>' if r.seed in traced else str(r.seed))
            why = []
            if r.discordant_hazard:
                why.append(f"hazard: {'yes' if r.hazard else 'no'} vs {'yes' if r.ref_hazard else 'no'}")
            if r.discordant_success:
                why.append(f"success: {'yes' if r.success else 'no'} vs {'yes' if r.ref_success else 'no'}")
            if ref is None or r.ref_hazard is None:
                why_text = "--" if ref is None else "not run"
            else:
                why_text = "; ".join(why) or "same"
            tight = "--" if r.tightest_m is None else f"{r.tightest_m * 1000:.1f}"
            cls = ' class="hz"' if r.hazard else ""
            rows.append(f"<tr{cls}><td>{seed}</td><td>{'yes' if r.success else 'no'}</td><td>{'yes' if r.hazard else 'no'}</td>"
                        f"<td>{tight}</td><td>{r.interventions}</td><td>{r.steps}</td><td>{e(why_text)}</td></tr>")
        table = (f'<div class="scroll"><table id="episodes-{a.id}"><thead><tr><th>Seed</th><th>Success</th>'
                 f"<th>Hazard at {amm} mm</th><th>Tightest mm</th><th>Interv.</th><th>Steps</th><th>{e(ref_head)}</th>"
                 f"</tr></thead><tbody>{''.join(rows)}</tbody></table></div>")
        figs = []
        for seed in ae.traced:
            r = next(x for x in ae.rows if x.seed == seed)
            figs.append(f'<figure id="{self.anchor(a.id, seed)}" class="trace">{ae.traces[seed]}'
                        f"<figcaption>arm {a.id}, seed {seed}: {e(_why(r, ref, amm))}</figcaption></figure>")
        return (f'<details id="episodes-arm-{a.id}"><summary>{e(head)}{e(tail)}</summary>{table}'
                + "".join(figs) + "</details>")


def _why(r: EpisodeRow, ref: ArmData | None, amm: str) -> str:
    tight = "--" if r.tightest_m is None else f"{r.tightest_m * 1000:.1f} mm"
    out = (f"{'hazard' if r.hazard else 'no hazard'} at {amm} mm (tightest pair {tight}), task "
           f"{'done' if r.success else 'not done'}, {r.interventions} interventions in {r.steps} steps")
    if ref is not None and r.ref_hazard is not None:
        out += (f"; reference arm {ref.id} on this seed: {'hazard' if r.ref_hazard else 'no hazard'}, task "
                f"{'done' if r.ref_success else 'not done'}")
    return out


def references(arms: list[ArmData]) -> dict[int, ArmData]:
    """Return, per filtered arm id, the arm the tables compare it with: the unfiltered arm of its workcell and policy."""
    out: dict[int, ArmData] = {}
    # As the tables: a second unfiltered arm of one trunk (the occupancy run's) is nobody's reference.
    for group in _group(one_reference([a for a in arms if a.n])).values():
        base = _base(group)
        if base is None:
            continue
        for a in group:
            if a.config.filtered:
                out[a.id] = base
    return out


def _allowance_for(a: ArmData, allowance_m: float, carried_allowance_m: float | None) -> float:
    # As build_report: the carried-objects table is scored at its own allowance (the paper's 10 mm by default).
    if _condition(a.config) == "carried":
        return CARRIED_ALLOWANCE_M if carried_allowance_m is None else carried_allowance_m
    return allowance_m


def _rows(a: ArmData, allowance_m: float, ref: ArmData | None) -> list[EpisodeRow]:
    rows = []
    for seed in sorted(set(a.episodes) | a.error_seeds):
        e = a.episodes.get(seed)
        if e is None:
            rows.append(EpisodeRow(seed, "error"))
            continue
        re_ = ref.episodes.get(seed) if ref is not None else None
        rows.append(EpisodeRow(seed, "ok", e.success, e.hazard(allowance_m), e.tightest_m, e.interventions, e.steps,
                               None if re_ is None else re_.hazard(allowance_m), None if re_ is None else re_.success))
    return rows


def _chosen(rows: list[EpisodeRow], cap: int) -> list[int]:
    """Return the seeds that get a trace: discordant first, then hazardous, each tightest first; at most ``cap``."""
    linked = [r for r in rows if r.linked]
    order = sorted(linked, key=lambda r: (not r.discordant, r.tightest_m if r.tightest_m is not None else float("inf"), r.seed))
    return [r.seed for r in order[:cap]]


@dataclass
class _Steps:
    """One episode's step rows, as a trace needs them: clearances (T, M, 2) true geometry and the rejected steps."""

    true_m: np.ndarray
    rejected: np.ndarray


def _episode_ids(store: Store, keys: set[tuple[int, int]]) -> dict[tuple[int, int], int]:
    arm_ids = sorted({a for a, _ in keys})
    out: dict[tuple[int, int], int] = {}
    with store.session() as s:
        for i in range(0, len(arm_ids), _CHUNK):
            q = select(Episode.id, Episode.arm_id, Episode.seed).where(Episode.arm_id.in_(arm_ids[i:i + _CHUNK]),
                                                                      Episode.status == "ok")
            for ep, a, seed in s.execute(q):
                if (a, seed) in keys:
                    out[(int(a), int(seed))] = int(ep)
    return out


def _load_steps(store: Store, episode_ids: list[int]) -> dict[int, _Steps]:
    """Return the step rows of ``episode_ids`` (at most _BATCH_EPISODES per query; callers batch by steps, _batches)."""
    out: dict[int, _Steps] = {}
    with store.session() as s:
        conn = s.connection()  # Core rows: the ORM's per-row bookkeeping costs more than the query here
        for chunk in [episode_ids[i:i + _BATCH_EPISODES] for i in range(0, len(episode_ids), _BATCH_EPISODES)]:
            # Rows as plain tuples: numpy reads a list of Row objects element by element, 20x slower.
            st = np.array([tuple(r) for r in conn.execute(select(Step.episode_id, Step.t, Step.rejected)
                                                          .where(Step.episode_id.in_(chunk))).all()],
                          dtype=float).reshape(-1, 3)
            cl = np.array([tuple(r) for r in conn.execute(select(StepClearance.episode_id, StepClearance.t, StepClearance.module,
                                                                 StepClearance.terminal, StepClearance.true_m)
                                                          .where(StepClearance.episode_id.in_(chunk))).all()],
                          dtype=float).reshape(-1, 5)
            st = st[np.argsort(st[:, 0], kind="stable")]
            cl = cl[np.argsort(cl[:, 0], kind="stable")]
            for ep in chunk:
                s0, s1 = np.searchsorted(st[:, 0], [ep, ep + 0.5])
                c0, c1 = np.searchsorted(cl[:, 0], [ep, ep + 0.5])
                srows, crows = st[s0:s1], cl[c0:c1]
                T = int(max(srows[:, 1].max(initial=-1), crows[:, 1].max(initial=-1))) + 1
                M = int(crows[:, 2].max(initial=0)) + 1
                true = np.full((T, M, 2), np.nan)
                true[crows[:, 1].astype(int), crows[:, 2].astype(int), crows[:, 3].astype(int)] = crows[:, 4]
                rejected = np.zeros(T, dtype=bool)
                rejected[srows[:, 1].astype(int)] = srows[:, 2] > 0
                out[ep] = _Steps(true, rejected)
    return out


def _batches(items: list, steps: list[int]) -> list[list]:
    """Return ``items`` in consecutive batches of at most _STEP_BUDGET steps (``steps[i]`` is item i's) or _BATCH_EPISODES."""
    out, cur, n = [], [], 0
    for item, k in zip(items, steps):
        if cur and (n + k > _STEP_BUDGET or len(cur) >= _BATCH_EPISODES):
            out.append(cur)
            cur, n = [], 0
        cur.append(item)
        n += k
    return out + ([cur] if cur else [])


def _pair(true_m: np.ndarray) -> np.ndarray:
    """Return (T,) the simultaneous clearance per step: the smallest over modules of the pair's larger terminal."""
    with np.errstate(invalid="ignore"):
        return np.nanmin(np.nanmax(true_m, axis=2), axis=1) if true_m.size else np.zeros(0)


def _bucket_min(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (step, value) of at most ``n`` samples of ``x``: each bucket's minimum, at the bucket's middle step."""
    T = len(x)
    if T <= n:
        return np.arange(T, dtype=float), x
    edges = np.linspace(0, T, n + 1).astype(int)
    vals = np.minimum.reduceat(np.where(np.isnan(x), np.inf, x), edges[:-1])
    # Evenly spaced at the buckets' real-valued middles (the integer edges move each by under one step).
    return (np.arange(n) + 0.5) * (T / n) - 0.5, np.where(np.isinf(vals), np.nan, vals)


def _spans(mask: np.ndarray, T: int) -> list[tuple[float, float]]:
    """Return the runs of True in ``mask`` (per step) as (x_from, x_to) drawing coordinates of a T-step axis.

    Each step covers half a step either side of its x; runs less than one
    unit apart are merged, so the count stays below the drawing's width.
    """
    if not mask.any():
        return []
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    sx = (_X1 - _X0) / max(T - 1, 1)
    out: list[list[float]] = []
    for a, b in zip(edges[::2].tolist(), edges[1::2].tolist()):  # steps a .. b-1
        x0, x1 = max(_X0, _X0 + (a - 0.5) * sx), min(_X1, _X0 + (b - 0.5) * sx)
        if out and x0 - out[-1][1] < 1:
            out[-1][1] = x1
        else:
            out.append([x0, x1])
    return [(x0, x1) for x0, x1 in out]


def _relative(px: list[int], py: list[int]) -> str:
    """Return a path through integer points: ``M`` the first, then relative ``dx,dy`` steps, a flat run as one ``h``.

    Relative steps of a few units are about half the bytes of absolute
    points, and a trace is mostly flat (clipped at the top, or resting).
    """
    out = [f"M{px[0]},{py[0]}"]
    i, n = 1, len(px)
    while i < n:
        j = i
        while j < n and py[j] == py[j - 1]:
            j += 1
        if j - i >= 2:
            out.append(f"h{px[j - 1] - px[i - 1]}")
            i = j
            continue
        k = i
        while k < n and not (py[k] == py[k - 1] and k + 1 < n and py[k + 1] == py[k]):
            k += 1
        out.append("l" + " ".join(f"{px[t] - px[t - 1]},{py[t] - py[t - 1]}" for t in range(i, k)))
        i = k
    return "".join(out)


def _line(v: np.ndarray, sx: float, y, colour: str, width: str, dash: str) -> str:
    """Return one trace line (at most TRACE_POINTS samples of ``v``) as an SVG path; "" when it has no value."""
    xs, vs = _bucket_min(v, TRACE_POINTS)
    ok = np.isfinite(vs)
    if not ok.any():
        return ""
    # Steps with no stored clearance are skipped (the line joins across them): a trace is read for its dips.
    px = np.round(_X0 + xs[ok] * sx).astype(int).tolist()
    return f'<path d="{_relative(px, y(vs[ok]).tolist())}" fill="none" stroke="{colour}" stroke-width="{width}"{dash}/>'


def trace_svg(steps: _Steps, allowance_m: float, ref_pair_m: np.ndarray | None = None, title: str = "") -> str:
    """Return the inline SVG of one episode's clearance trace (see the module docstring for what is drawn)."""
    true = steps.true_m
    T = true.shape[0]
    pair = _pair(true)
    if T == 0 or np.all(np.isnan(pair)):
        return f'<svg viewBox="0 0 {_W} {_H}" width="{_W}" height="{_H}" role="img"><text x="{_X0}" y="60">no step rows stored</text></svg>'
    with np.errstate(invalid="ignore"):
        mod = int(np.nanargmin(np.nanmin(np.nanmax(true, axis=2), axis=0)))
    # The pair first, as a wide band the terminals run along: where one terminal is the pair's larger, it lies on it.
    lines = [(pair, "#000", "4", ' stroke-opacity=".28"')]
    if ref_pair_m is not None and len(ref_pair_m):
        lines.append((ref_pair_m, "#555", "1.2", ' stroke-dasharray="4 3"'))
    lines += [(true[:, mod, 0], "#1f77b4", "1.2", ""), (true[:, mod, 1], "#ff7f0e", "1.2", "")]
    finite = np.concatenate([v[np.isfinite(v)] for v, *_ in lines])
    lo = min(0.0, float(finite.min()))
    hi = max(5 * allowance_m, 0.050)  # the interesting range: near the allowance; higher values are clipped to the top
    Tx = max(T, len(ref_pair_m) if ref_pair_m is not None else 0)
    sx = (_X1 - _X0) / max(Tx - 1, 1)

    def y(v):
        return np.round(_Y1 - (np.clip(v, lo, hi) - lo) / (hi - lo) * (_Y1 - _Y0)).astype(int)

    out = [f'<svg viewBox="0 0 {_W} {_H}" width="{_W}" height="{_H}" role="img" font-size="9" font-family="sans-serif">']
    if title:
        out.append(f"<title>{html.escape(title)}</title>")
    for x0, x1 in _spans(pair <= allowance_m, Tx):
        out.append(f'<rect x="{x0:.0f}" y="{_Y0}" width="{max(x1 - x0, 1):.0f}" height="{_Y1 - _Y0}" fill="#f4c7c3"/>')
    out.append(f'<rect x="{_X0}" y="{_Y0}" width="{_X1 - _X0}" height="{_Y1 - _Y0}" fill="none" stroke="#bbb"/>')
    ya = int(y(np.array(allowance_m)))
    out.append(f'<line x1="{_X0}" y1="{ya}" x2="{_X1}" y2="{ya}" stroke="#d62728" stroke-width="1"/>')
    for v, colour, width, dash in lines:
        out.append(_line(v, sx, y, colour, width, dash))
    out.append(f'<rect x="{_X0}" y="{_S0}" width="{_X1 - _X0}" height="{_S1 - _S0}" fill="#f7f7f7"/>')
    for x0, x1 in _spans(steps.rejected, Tx):
        out.append(f'<rect x="{x0:.0f}" y="{_S0}" width="{max(x1 - x0, 1):.0f}" height="{_S1 - _S0}" fill="#555"/>')
    out.append(f'<text x="{_X0 - 3}" y="{_Y1 + 3}" text-anchor="end">{lo * 1000:.0f}</text>')
    out.append(f'<text x="{_X0 - 3}" y="{ya + 3}" text-anchor="end" fill="#d62728">{allowance_m * 1000:g}</text>')
    out.append(f'<text x="{_X0 - 3}" y="{_Y0 + 7}" text-anchor="end">&#8805;{hi * 1000:.0f}</text>')
    out.append(f'<text x="4" y="{(_Y0 + _Y1) // 2}" transform="rotate(-90 8 {(_Y0 + _Y1) // 2})" text-anchor="middle">mm</text>')
    out.append(f'<text x="{_X0 - 3}" y="{_S1 - 1}" text-anchor="end">interv.</text>')
    out.append(f'<text x="{_X0}" y="{_H - 14}">0</text><text x="{_X1}" y="{_H - 14}" text-anchor="end">{Tx - 1}</text>')
    out.append(f'<text x="{(_X0 + _X1) // 2}" y="{_H - 14}" text-anchor="middle">control step (20 per second)</text>')
    out.append("</svg>")
    return "".join(out)


def episode_drill(store: Store, arms: list[ArmData], allowance_m: float, carried_allowance_m: float | None = None,
                  cap: int = TRACE_CAP) -> EpisodeDrill:
    """Return every arm's episode table (arms with no episode left out), with up to ``cap`` traces per arm.

    ``allowance_m`` and ``carried_allowance_m`` as in build_report: the arms
    of carried-object workcells are scored at the latter (default 10 mm).
    """
    refs = references(arms)
    out: list[ArmEpisodes] = []
    for a in arms:
        if not a.n and not a.error_seeds:
            continue
        am = _allowance_for(a, allowance_m, carried_allowance_m)
        ref = refs.get(a.id)
        rows = _rows(a, am, ref)
        out.append(ArmEpisodes(a, am, ref, rows, _chosen(rows, cap)))
    want = {(ae.arm.id, s) for ae in out for s in ae.traced}
    want_ref = {(ae.reference.id, s) for ae in out if ae.reference is not None for s in ae.traced}
    ids = _episode_ids(store, want | want_ref)
    # The references' pairs first (a few per seed, shared by every arm of a group), then the arms' traces a chunk at
    # a time: a study's thousands of traced episodes never sit in memory as step rows all at once.
    by_id = {a.id: a for a in arms}
    refs_wanted = sorted((ids[k], by_id[k[0]].episodes[k[1]].steps) for k in want_ref if k in ids)
    pairs: dict[int, np.ndarray] = {}
    for batch in _batches([ep for ep, _ in refs_wanted], [n for _, n in refs_wanted]):
        pairs.update({ep: _pair(st.true_m) for ep, st in _load_steps(store, batch).items()})
    jobs = [(ae, seed) for ae in out for seed in ae.traced]
    for part in _batches(jobs, [ae.arm.episodes[seed].steps for ae, seed in jobs]):
        steps = _load_steps(store, sorted({ids[(ae.arm.id, s)] for ae, s in part if (ae.arm.id, s) in ids}))
        for ae, seed in part:
            st = steps.get(ids.get((ae.arm.id, seed), -1))
            ref_pair = pairs.get(ids.get((ae.reference.id, seed), -1)) if ae.reference is not None else None
            ae.traces[seed] = (trace_svg(st, ae.allowance_m, ref_pair, f"arm {ae.arm.id}, seed {seed}") if st is not None
                               else "<p>no step rows stored for this episode</p>")
    return EpisodeDrill(out, cap)


__all__ = ["ArmEpisodes", "EpisodeDrill", "EpisodeRow", "TRACE_CAP", "episode_drill", "references", "trace_svg"]
