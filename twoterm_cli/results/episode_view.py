"""One stored episode, looked at closely: its summary and its clearance trace (``twoterm episode``).

A step's clearances are those of the state the step's decision was made on,
before that step's action (docs/schema.md), so the trace at step t is what
the filter judged the policy's command at t against.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy import select

from ..arms import ArmConfig
from ..errors import InputError
from .report.styles import fallback_style
from ..store import Arm, Episode, Step, StepClearance, Store


class EpisodeNotFound(InputError):
    """The asked-for arm or (arm, seed) episode is not in the database."""


@dataclass
class EpisodeTrace:
    """One stored episode's steps. Clearances (T, M, 2) in metres; ``fallback[t]`` None when admitted."""

    arm_id: int
    arm: ArmConfig
    seed: int
    status: str
    error: str | None
    success: bool
    true_m: np.ndarray
    seen_m: np.ndarray
    rejected: np.ndarray
    fallback: list
    payload_m: np.ndarray  # (T, 3) world frame

    @property
    def steps(self) -> int:
        return len(self.rejected)

    @property
    def pair_m(self) -> np.ndarray:
        """Return (T, M): each module pair's simultaneous clearance, the larger of its two terminals' (true)."""
        return self.true_m.max(axis=2)


def load_trace(store: Store, arm_id: int, seed: int) -> EpisodeTrace:
    """Return the stored episode of ``arm_id`` at ``seed``; raise EpisodeNotFound saying what there is."""
    with store.session() as s:
        arm = s.get(Arm, arm_id)
        if arm is None:
            n = s.scalar(select(Arm.id).order_by(Arm.id.desc()).limit(1))
            hint = f"arms are 1..{n}" if n else "the database holds no arms"
            raise EpisodeNotFound(f"no arm {arm_id} in {store.display_url} ({hint}; `twoterm sql \"SELECT * FROM arms\"` lists them)")
        ep = s.scalar(select(Episode).where(Episode.arm_id == arm_id, Episode.seed == seed))
        if ep is None:
            seeds = sorted(s.scalars(select(Episode.seed).where(Episode.arm_id == arm_id)))
            have = f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} episodes)" if seeds else "no episodes"
            raise EpisodeNotFound(f"arm {arm_id} has no episode at seed {seed}; it has {have}")
        cfg = ArmConfig.from_json(arm.config_json)
        steps = s.execute(select(Step.t, Step.rejected, Step.fallback, Step.payload_x_m, Step.payload_y_m, Step.payload_z_m)
                          .where(Step.episode_id == ep.id).order_by(Step.t)).all()
        cl = s.execute(select(StepClearance.t, StepClearance.module, StepClearance.terminal, StepClearance.true_m,
                              StepClearance.seen_m).where(StepClearance.episode_id == ep.id)).all()
        status, error, success = ep.status, ep.error, bool(ep.success)
        M = int(ep.n_modules or 1)
    T = len(steps)
    true = np.full((T, M, 2), np.nan)
    seen = np.full((T, M, 2), np.nan)
    for t, m, j, tr, se in cl:
        true[t, m, j], seen[t, m, j] = tr, se
    return EpisodeTrace(arm_id, cfg, seed, status, error, success, true, seen,
                        np.array([bool(r[1]) for r in steps], dtype=bool), [r[2] for r in steps],
                        np.array([r[3:6] for r in steps], dtype=float).reshape(T, 3))


def summary(tr: EpisodeTrace, allowance_m: float) -> dict:
    """Return the episode's summary as plain data (millimetres where it says _mm)."""
    mm = lambda v: None if v is None else round(float(v) * 1000, 2)  # noqa: E731
    out = {"arm": tr.arm_id, "label": tr.arm.label(), "workcell": tr.arm.workcell, "policy": tr.arm.policy,
           "seed": tr.seed, "status": tr.status, "success": tr.success, "steps": tr.steps,
           "allowance_mm": mm(allowance_m)}
    if tr.status != "ok":
        return {**out, "error": tr.error}
    pair = tr.pair_m
    t, m = np.unravel_index(int(np.nanargmin(pair)), pair.shape) if tr.steps else (None, None)
    hits = np.flatnonzero((pair <= allowance_m).any(axis=1))
    rej = np.flatnonzero(tr.rejected)
    out.update({
        "hazard": bool(hits.size), "first_hazard_step": int(hits[0]) if hits.size else None,
        "interventions": int(rej.size), "intervention_rate": float(rej.size / tr.steps) if tr.steps else 0.0,
        "first_intervention": None,
        "tightest_mm": mm(pair[t, m]) if t is not None else None,
        "tightest_at": None if t is None else {"step": int(t), "module": int(m),
                                               "terminals_mm": [mm(v) for v in tr.true_m[t, m]],
                                               "payload_mm": [mm(v) for v in tr.payload_m[t]]},
    })
    if rej.size:
        f = int(rej[0])
        out["first_intervention"] = {
            "step": f, "fallback": tr.fallback[f],
            "true_mm": [[mm(v) for v in mod] for mod in tr.true_m[f]],
            "seen_mm": [[mm(v) for v in mod] for mod in tr.seen_m[f]],
        }
        out["fallbacks"] = {k: int(sum(1 for x in tr.fallback if x == k)) for k in sorted({x for x in tr.fallback if x})}
    return out


_TERMINAL_COLOURS = ("#d62728", "#303030")  # busbar 0 red, busbar 1 black, as the built model
_HAZARD_COLOURS = ("#ff7f0e", "#9467bd")  # the first episode's hazard steps; the compared one's (hatched)
_STYLES = ("-", "--", ":", "-.")


def hazard_intervals(pair_m: np.ndarray, allowance_m: float) -> list[tuple[int, int]]:
    """Return the [first, last] steps of each run of steps whose pair clearance (T,) is within ``allowance_m``."""
    hit = np.asarray(pair_m) <= allowance_m
    out, start = [], None
    for t, h in enumerate(hit):
        if h and start is None:
            start = t
        if not h and start is not None:
            out.append((start, t - 1))
            start = None
    if start is not None:
        out.append((start, len(hit) - 1))
    return out


def _who(tr: EpisodeTrace, many: bool) -> str:
    return f" [arm {tr.arm_id}]" if many else ""


def plot_traces(traces: list[EpisodeTrace], path: str | Path, allowance_m: float, width_in: float = 7.5) -> Path:
    """Draw :func:`trace_figure` into ``path`` (PNG, PDF or SVG by its suffix); return the path."""
    import matplotlib.pyplot as plt

    from .report.figure import fixed_metadata

    fig = trace_figure(traces, allowance_m, width_in)
    path = Path(path)
    try:
        fig.savefig(path, bbox_inches="tight", metadata=fixed_metadata(path))  # same episode, same bytes
    finally:
        plt.close(fig)
    return path


def trace_figure(traces: list[EpisodeTrace], allowance_m: float, width_in: float = 7.5):
    """Return the clearance-trace figure of the first episode (and the others, same seed, overlaid).

    One clearance panel per module: both terminals' true clearances (and the
    seen ones under sensing error), the pair's larger one, the allowance, the
    arm's margin and floor, and the steps where the pair is within the
    allowance shaded. Below them, on their own axis, the steps where each
    arm's filter intervened, one row per arm, marked by fallback. The y range
    holds every value drawn (clearances are stored up to the distance query's
    cap, 250 mm).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..filter.registry import label as kind_label
    from ..policies.registry import label as policy_label
    from .report.data import ArmData
    from .report.tables import filter_label

    base = traces[0]
    ok = [tr for tr in traces if tr.status == "ok" and tr.steps]
    M = base.true_m.shape[1]
    many = len(traces) > 1
    fig = plt.figure(figsize=(width_in, 1.3 + 2.6 * M + 0.35 * len(traces)), dpi=110)
    grid = fig.add_gridspec(M + 1, 1, height_ratios=[3.0] * M + [0.45 + 0.3 * len(traces)], hspace=0.12)
    axes = [fig.add_subplot(grid[0])]
    axes += [fig.add_subplot(grid[i], sharex=axes[0]) for i in range(1, M + 1)]
    arm = base.arm
    lines_mm = [allowance_m * 1000] + [v * 1000 for v in (arm.margin_m, arm.floor_m) if v is not None]
    for m, ax in enumerate(axes[:M]):
        values = list(lines_mm) + [0.0]
        for k, tr in enumerate(traces):
            if tr not in ok or m >= tr.true_m.shape[1]:
                continue
            t = np.arange(tr.steps)
            who, alpha, ls = _who(tr, many), (1.0 if k == 0 else 0.6), _STYLES[k % 4]
            for a, b in hazard_intervals(tr.pair_m[:, m], allowance_m):
                ax.axvspan(a - 0.5, b + 0.5, color=_HAZARD_COLOURS[k % 2], alpha=0.22 if k == 0 else 0.12,
                           hatch=None if k == 0 else "//", lw=0, label=f"hazard: pair within allowance{who}")
            # The pair's simultaneous clearance (the larger of the two) is what the allowance and conjunctive margin judge.
            ax.plot(t, tr.pair_m[:, m] * 1000, ls, color="#1f77b4", lw=4, alpha=0.25 * alpha,
                    label=f"pair: larger of the two{who}")
            for j in (0, 1):
                ax.plot(t, tr.true_m[:, m, j] * 1000, ls, color=_TERMINAL_COLOURS[j], lw=1.3, alpha=alpha,
                        label=f"terminal {j} (true){who}")
                values += list(tr.true_m[:, m, j] * 1000)
                if not np.allclose(tr.seen_m[:, m, j], tr.true_m[:, m, j], equal_nan=True):
                    ax.plot(t, tr.seen_m[:, m, j] * 1000, ls, color=_TERMINAL_COLOURS[j], lw=0.8, alpha=0.45,
                            label=f"terminal {j} (seen by the filter){who}")
                    values += list(tr.seen_m[:, m, j] * 1000)
        ax.axhline(allowance_m * 1000, color="#ff7f0e", lw=1, ls="--", label=f"allowance {allowance_m * 1000:g} mm")
        if arm.margin_m is not None:
            ax.axhline(arm.margin_m * 1000, color="#1f77b4", lw=1, ls="-.", label=f"margin {arm.margin_m * 1000:g} mm")
        if arm.floor_m is not None:
            ax.axhline(arm.floor_m * 1000, color="#17becf", lw=1, ls=":", label=f"floor {arm.floor_m * 1000:g} mm")
        ax.axhline(0, color="grey", lw=0.6)
        finite = np.asarray(values, dtype=float)
        finite = finite[np.isfinite(finite)]
        lo, hi = float(finite.min()), float(finite.max())
        pad = 0.04 * (hi - lo) + 1.0
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"terminal clearance (mm)\nmodule {m}" if M > 1 else "terminal clearance (mm)")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.tick_params(labelbottom=False)
    # Interventions: their own axis, one row per arm (top: the first), marked by fallback.
    iv = axes[M]
    for k, tr in enumerate(traces):
        rej = np.flatnonzero(tr.rejected) if tr.status == "ok" else np.zeros(0, dtype=int)
        for fb in sorted({tr.fallback[i] or "?" for i in rej}):
            idx = [i for i in rej if (tr.fallback[i] or "?") == fb]
            style = fallback_style(fb)  # the same marker and colour as in every report figure
            iv.plot(idx, [k] * len(idx), style.marker, color=style.color, ms=4, ls="none",
                    alpha=1.0 if k == 0 else 0.7, label=f"intervention: {kind_label(fb)}")
    iv.set_ylim(len(traces) - 0.5, -0.5)
    iv.set_yticks(range(len(traces)))
    iv.set_yticklabels([f"arm {tr.arm_id}" if tr.arm.filtered else f"arm {tr.arm_id} (no filter)" for tr in traces]
                       if many else ["filter" if base.arm.filtered else "no filter"], fontsize=8)
    iv.set_ylabel("interventions", fontsize=8)
    iv.grid(True, axis="x", lw=0.3, alpha=0.5)
    n = max((tr.steps for tr in traces), default=0) or 1  # an episode that failed at once has no steps
    axes[0].set_xlim(-0.5 - 0.01 * n, n - 0.5 + 0.01 * n)
    iv.set_xlabel(f"control step (20 Hz; {base.steps / 20:.1f} s in all)")
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(0.91, 0.88), fontsize=7, frameon=True)
    names = "\n".join(f"arm {tr.arm_id}: {filter_label(ArmData(tr.arm_id, tr.arm, {}))} "
                       f"({'task done' if tr.success else 'task not done'})" for tr in traces)
    fig.suptitle(f"{base.arm.workcell}, {policy_label(base.arm.policy, base.arm.workcell)} policy, seed {base.seed}\n{names}", fontsize=9,
                 x=0.5, y=0.995, va="top")
    fig.subplots_adjust(left=0.11, right=0.9, top=1 - (0.32 + 0.16 * len(traces)) / fig.get_figheight(), bottom=0.09)
    return fig
