"""Episode videos: re-simulate a stored episode with an offscreen camera, check it, overlay, write MP4 and a PNG strip.

An episode is decided by its arm's identity and seed (docs/guarantees.md), so
it is rendered by simulating it again, not from stored images. Before any
frame is written the re-simulated record is compared with the stored steps
(length, rejections, fallbacks, payload path, true clearances); a mismatch
(an episode stored by an older simulation, another machine's floating point)
is refused with :class:`RenderMismatch`, so a video never shows an episode the
database does not hold. Needs the ``render`` extra (imageio, imageio-ffmpeg,
Pillow).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select

from ...arms import ArmConfig
from ...running.build import make_filter, make_noise, make_occupancy
from ...errors import InputError, TwotermError
from ...rollout.records import EpisodeRecord
from ...store import Arm, Episode, Step, StepClearance, Store

#: Positions and clearances of the re-simulation must match the stored ones this closely (metres).
MATCH_TOL_M = 1e-6
FPS = 20  # the control rate: one frame per control step, real time


class RenderMismatch(TwotermError):
    """The re-simulated episode differs from the stored one; the video would not show the stored episode."""


class RenderDependencyMissing(InputError):
    """The render extra (imageio, imageio-ffmpeg, Pillow) is not installed."""


@dataclass
class StoredEpisode:
    """The stored per-step record of one (arm, seed)."""

    arm_id: int
    arm: ArmConfig
    seed: int
    success: bool | None
    payload_pos: np.ndarray  # (T, 3)
    rejected: np.ndarray  # (T,)
    fallback: list  # (T,) str | None
    slack: np.ndarray  # (T,) NaN unfiltered
    true_clearance: np.ndarray  # (T, M, 2)


@dataclass
class Rendered:
    """One arm's re-simulated episode and its raw frames: frames[t] is the state decided on at step t; one more at the end."""

    arm: ArmConfig
    record: EpisodeRecord
    frames: list[np.ndarray]
    sim_s: float


def find_arm(store: Store, ref: str) -> tuple[int, ArmConfig]:
    """Return (id, config) of the arm ``ref``: its id, or a unique prefix (>= 6 characters) of its config hash."""
    ref = str(ref).strip()
    with store.session() as s:
        if ref.isdigit():
            row = s.execute(select(Arm.id, Arm.config_json).where(Arm.id == int(ref))).first()
            rows = [row] if row else []
        elif len(ref) >= 6:
            rows = list(s.execute(select(Arm.id, Arm.config_json).where(Arm.config_hash.startswith(ref.lower()))))
        else:
            raise InputError(f"--arm must be an arm id or at least 6 characters of its config hash, got {ref!r}")
        if not rows:
            raise InputError(f"no arm {ref!r} in the database (list them: twoterm sql \"SELECT id, predicate, margin_m FROM arms\")")
        if len(rows) > 1:
            raise InputError(f"arm hash prefix {ref!r} matches {len(rows)} arms; give more characters or the id")
        return rows[0][0], ArmConfig.from_json(rows[0][1])


def load_episode(store: Store, ref: str, seed: int) -> StoredEpisode:
    """Return the stored steps of arm ``ref`` at ``seed``; raise InputError if there is no ok episode."""
    arm_id, arm = find_arm(store, ref)
    with store.session() as s:
        ep = s.execute(select(Episode.id, Episode.status, Episode.success, Episode.n_modules)
                       .where(Episode.arm_id == arm_id, Episode.seed == int(seed))).first()
        if ep is None:
            raise InputError(f"arm {arm_id} ({arm.label()}) has no episode at seed {seed}")
        if ep.status != "ok":
            raise InputError(f"arm {arm_id} seed {seed} ended in a simulation error; there is nothing to render")
        steps = list(s.execute(select(Step.t, Step.payload_x_m, Step.payload_y_m, Step.payload_z_m, Step.rejected,
                                      Step.fallback, Step.slack_m).where(Step.episode_id == ep.id).order_by(Step.t)))
        clear = list(s.execute(select(StepClearance.t, StepClearance.module, StepClearance.terminal, StepClearance.true_m)
                               .where(StepClearance.episode_id == ep.id)))
    T, M = len(steps), int(ep.n_modules)
    true = np.full((T, M, 2), np.nan)
    for t, m, j, v in clear:
        true[t, m, j] = v
    return StoredEpisode(
        arm_id, arm, int(seed), ep.success,
        payload_pos=np.array([[r.payload_x_m, r.payload_y_m, r.payload_z_m] for r in steps]).reshape(T, 3),
        rejected=np.array([bool(r.rejected) for r in steps], dtype=bool),
        fallback=[r.fallback for r in steps],
        slack=np.array([np.nan if r.slack_m is None else r.slack_m for r in steps], dtype=float),
        true_clearance=true,
    )


class _FramedWorkcell:
    """A Workcell that renders a frame after reset and after every step (rendering only reads the state)."""

    def __init__(self, workcell, camera):
        self._wc, self._camera = workcell, camera
        self.frames: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self._wc, name)

    def reset(self, seed, layout_rng):
        obs = self._wc.reset(seed, layout_rng)
        self.frames = [self._camera.frame()]
        return obs

    def step(self, action):
        obs = self._wc.step(action)
        self.frames.append(self._camera.frame())
        return obs


def nearest_module(true_clearance: np.ndarray) -> int:
    """Return the module whose pair came nearest (smallest larger-of-two clearance over the steps); 0 if none."""
    if true_clearance.size == 0 or np.isnan(true_clearance).all():
        return 0
    return int(np.nanargmin(np.nanmin(np.nanmax(true_clearance, axis=2), axis=0)))


def simulate(arm: ArmConfig, seed: int, width: int = 320, height: int = 240, workcells: dict | None = None,
             view=None) -> Rendered:
    """Return arm ``arm``'s episode at ``seed`` simulated again from its identity, with one frame per step.

    ``workcells`` caches built workcells between calls (arms of one workcell
    and backend share one, as in the executor); they are the caller's to close.
    ``view`` is the camera's :class:`~twoterm_cli.workcells.camera.View` (by default the overview).
    """
    from ...rollout.episodes import run_episode
    from ...policies.registry import make_policy
    from ...workcells.camera import WorkcellCamera
    from ...workcells.env import Workcell
    from ...workcells.spec import WorkcellSpec, load

    policy_opts = {k: v for k, v in arm.extra.items() if k != "occupancy"}
    spec = WorkcellSpec.from_data(arm.workcell_spec) if arm.workcell_spec else load(arm.workcell)
    policy = make_policy(arm.policy, spec, **policy_opts)
    key = (arm.workcell_digest or arm.workcell, bool(policy.needs_image), arm.backend)
    own = workcells is None
    cache = {} if own else workcells
    if key not in cache:
        cache[key] = Workcell(spec, camera=bool(policy.needs_image), backend=arm.backend)
    wc = cache[key]
    try:
        cam = WorkcellCamera(wc, width, height) if view is None else WorkcellCamera(wc, width, height, view)
        try:
            framed = _FramedWorkcell(wc, cam)
            t0 = time.perf_counter()
            res = run_episode(framed, policy, seed, make_filter(arm), make_noise(arm),
                              instruction=policy_opts.get("instruction"), max_steps=arm.max_steps,
                              occupancy=make_occupancy(arm))
            sim_s = time.perf_counter() - t0
        finally:
            cam.close()
    finally:
        if own:
            wc.close()
    rec = res.record
    if rec.status != "ok":
        raise RenderMismatch(f"the re-simulation of seed {seed} failed ({rec.error}) but the stored episode did not")
    # Settle steps (policies that ask for them) come before step 0.
    frames = framed.frames[-(rec.steps + 1):]
    return Rendered(arm, rec, frames, sim_s)


def check_match(stored: StoredEpisode, rec: EpisodeRecord) -> None:
    """Raise RenderMismatch unless ``rec`` reproduces the stored steps (same length, decisions, path, clearances)."""
    where = f"arm {stored.arm_id} seed {stored.seed}"
    hint = ("; it was stored by another simulation (sim_version, library versions or machine); rerun the episode "
            "into a fresh database to render it")
    n = len(stored.rejected)
    if rec.steps != n:
        raise RenderMismatch(f"{where}: re-simulated {rec.steps} steps, stored {n}{hint}")
    bad = np.flatnonzero(rec.rejected != stored.rejected)
    if bad.size:
        raise RenderMismatch(f"{where}: filter decision differs at step {bad[0]}{hint}")
    fb = [t for t in range(n) if (rec.fallback[t] or None) != (stored.fallback[t] or None)]
    if fb:
        raise RenderMismatch(f"{where}: fallback differs at step {fb[0]}{hint}")
    for name, a, b in (("payload position", rec.payload_pos, stored.payload_pos),
                       ("true clearance", rec.true_clearance, stored.true_clearance)):
        err = np.abs(a - b).reshape(n, -1).max(axis=1) if n else np.zeros(0)
        err[np.isnan(a).reshape(n, -1).any(axis=1) != np.isnan(b).reshape(n, -1).any(axis=1)] = np.inf
        if (err > MATCH_TOL_M).any():
            t = int(np.argmax(err > MATCH_TOL_M))
            by = "is missing on one side" if np.isinf(err[t]) else f"differs by {err[t] * 1000:.3g} mm"
            raise RenderMismatch(f"{where}: {name} {by} at step {t}{hint}")


def render_arm(store: Store, ref: str, seed: int, width: int = 320, height: int = 240) -> tuple[StoredEpisode, Rendered]:
    """Return the stored episode of arm ``ref`` at ``seed`` and its checked re-simulation with frames."""
    stored = load_episode(store, ref, seed)
    rendered = simulate(stored.arm, seed, width, height)
    check_match(stored, rendered.record)
    return stored, rendered
