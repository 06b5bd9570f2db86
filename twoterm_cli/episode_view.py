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

from .arms import ArmConfig
from .errors import InputError
from .report.styles import fallback_style
from .store import Arm, Episode, Step, StepClearance, Store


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


#: Marker per fallback in the clearance plot (the same across every plot).
_TERMINAL_COLOURS = ("#d62728", "#303030")  # busbar 0 red, busbar 1 black, as the built model


def plot_traces(traces: list[EpisodeTrace], path: str | Path, allowance_m: float, width_in: float = 7.0) -> Path:
    """Draw the clearance trace of the first episode (and overlay the others, same seed) into ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = traces[0]
    M = base.true_m.shape[1]
    fig, axes = plt.subplots(M, 1, figsize=(width_in, 2.4 + 1.6 * M), dpi=110, sharex=True, squeeze=False)
    styles = ("-", "--", ":", "-.")
    dt = 1.0 / 20  # control at 20 Hz
    for m, ax in enumerate(axes[:, 0]):
        # Intervention marks go in a band below every curve, one row per arm.
        lo = min([0.0] + [float(np.nanmin(tr.true_m[:, m])) * 1000 for tr in traces
                          if tr.status == "ok" and tr.steps and m < tr.true_m.shape[1]])
        for k, tr in enumerate(traces):
            if tr.status != "ok" or m >= tr.true_m.shape[1]:
                continue
            t = np.arange(tr.steps)
            who = "" if len(traces) == 1 else f" [arm {tr.arm_id}]"
            alpha = 1.0 if k == 0 else 0.6
            # The pair's simultaneous clearance (the larger of the two) is what the allowance and conjunctive margin judge.
            ax.plot(t, tr.pair_m[:, m] * 1000, styles[k % 4], color="#1f77b4", lw=4, alpha=0.25 * alpha,
                    label=f"pair: larger of the two{who}")
            for j in (0, 1):
                ax.plot(t, tr.true_m[:, m, j] * 1000, styles[k % 4], color=_TERMINAL_COLOURS[j], lw=1.3, alpha=alpha,
                        label=f"terminal {j} true{who}")
                if not np.allclose(tr.seen_m[:, m, j], tr.true_m[:, m, j], equal_nan=True):
                    ax.plot(t, tr.seen_m[:, m, j] * 1000, styles[k % 4], color=_TERMINAL_COLOURS[j], lw=0.8, alpha=0.45,
                            label=f"terminal {j} seen{who}")
            rej = np.flatnonzero(tr.rejected)
            for fb in sorted({tr.fallback[i] or "?" for i in rej}):
                idx = [i for i in rej if (tr.fallback[i] or "?") == fb]
                style = fallback_style(fb)  # the same marker and colour as in every report figure
                marker, colour = style.marker, style.color
                y = lo - 4 - 4 * k
                ax.plot(idx, [y] * len(idx), marker, color=colour, ms=3.5, ls="none", alpha=alpha,
                        label=f"intervention: {fb}{who}")
        ax.axhline(allowance_m * 1000, color="#ff7f0e", lw=1, ls="--", label=f"allowance {allowance_m * 1000:g} mm")
        arm = base.arm
        if arm.margin_m is not None:
            ax.axhline(arm.margin_m * 1000, color="#1f77b4", lw=1, ls="-.", label=f"margin {arm.margin_m * 1000:g} mm")
        if arm.floor_m is not None:
            ax.axhline(arm.floor_m * 1000, color="#17becf", lw=1, ls=":", label=f"floor {arm.floor_m * 1000:g} mm")
        ax.axhline(0, color="grey", lw=0.6)
        top = max(60.0, min(250.0, 3 * max(allowance_m * 1000, arm.margin_m * 1000 if arm.margin_m else 0)))
        ax.set_ylim(lo - 4 - 4 * len(traces), top)
        ax.set_ylabel(f"module {m}\nclearance (mm)")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=True)
    axes[-1, 0].set_xlabel(f"control step (20 Hz; {dt * base.steps:.1f} s in all)")
    names = "; ".join(f"arm {tr.arm_id}: {tr.arm.label()}" for tr in traces)
    ok = ", ".join(f"{'success' if tr.success else 'failure'}" for tr in traces)
    fig.suptitle(f"{base.arm.workcell}, seed {base.seed}: {names} ({ok})", fontsize=9)
    fig.tight_layout()
    from .report.figure import fixed_metadata

    path = Path(path)
    fig.savefig(path, bbox_inches="tight", metadata=fixed_metadata(path))
    plt.close(fig)
    return path
