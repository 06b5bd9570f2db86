"""The rollout loop: policy -> optional runtime filter -> workcell, scored on true geometry."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .control import FORECAST_GAIN_M
from .filter import RuntimeFilter, displacements
from .filter.forecast import gain_table, step_displacement
from .filter.geometry import QUERIES
from .geometry import BiasedGeometry, SensingNoise
from .store.records import EpisodeRecord
from .workcells.env import SimulationError, Workcell

#: Random streams derived from an episode seed (SeedSequence entropy [seed, stream]).
LAYOUT_STREAM, NOISE_STREAM = 1, 2

#: Allowances (m) whose hazard flags an episode summary reports.
SUMMARY_ALLOWANCES_M = (0.010, 0.020, 0.030, 0.040, 0.050)


def episode_rng(seed: int, stream: int) -> np.random.Generator:
    """Return the generator of one named random stream of an episode."""
    return np.random.default_rng([int(seed), int(stream)])


@dataclass
class EpisodeResult:
    """An episode record and the summary figures derived from it."""

    record: EpisodeRecord

    @property
    def hazards(self) -> dict[float, bool]:
        """Return hazard flags at the summary allowances (10-50 mm)."""
        return {eps: self.record.hazard(eps) for eps in SUMMARY_ALLOWANCES_M}

    @property
    def no_direction(self) -> int:
        """Return the barrier-projection interventions that found no correction and held."""
        nd = self.record.no_direction
        return 0 if nd is None else int(nd.sum())


def run_episode(workcell: Workcell, policy, seed: int, runtime_filter: RuntimeFilter | None = None,
                noise: SensingNoise = SensingNoise(), instruction: str | None = None,
                max_steps: int | None = None, occupancy: "Occupancy | None" = None) -> EpisodeResult:
    """Run one episode at ``seed`` and return its record; a simulation error ends it with status 'error'.

    Per step it records, at the state where the decision is made: payload
    position, true clearance to every terminal, the clearances the filter saw
    (true plus the episode's sensing bias), whether the predicate rejected the
    command, the fallback, the slack, contact, and the commanded and executed
    translation. With ``occupancy``, every predicate it holds is also
    evaluated offline on the forecast of the policy's command at every step.
    """
    t0 = time.perf_counter()
    spec = workcell.spec
    steps = spec.max_steps if max_steps is None else min(max_steps, spec.max_steps)
    M = len(spec.modules)
    try:
        obs = workcell.reset(seed, episode_rng(seed, LAYOUT_STREAM))
        policy.reset(seed, instruction or spec.instruction)
        bias = noise.draw(episode_rng(seed, NOISE_STREAM), M)
        geo = workcell.geometry
        seen = BiasedGeometry(geo, bias) if noise.kind != "none" else geo
        hold = np.zeros(workcell.action_dim)
        hold[-1] = -1.0
        for _ in range(getattr(policy, "settle_steps", 0)):
            obs = workcell.step(hold)
        pos = np.zeros((steps, 3))
        true = np.zeros((steps, M, 2))
        rejected = np.zeros(steps, dtype=bool)
        fallback = np.empty(steps, dtype=object)
        slack = np.full(steps, np.nan)
        contact = np.zeros(steps, dtype=bool)
        cmd = np.zeros((steps, 3))
        exe = np.zeros((steps, 3))
        held = np.zeros(steps, dtype=bool)
        nodir = np.zeros(steps, dtype=bool)
        active = occupancy.counter() if occupancy is not None else None
        success = False
        n = 0
        for t in range(steps):
            action = np.asarray(policy.act(obs), dtype=float)
            pos[t] = obs.payload_pos
            true[t] = geo.true_terminal_clearances()
            contact[t] = geo.in_contact()
            cmd[t] = action[:3]
            if runtime_filter is not None:
                executed, dec = runtime_filter.step(action, seen)
                rejected[t], fallback[t], slack[t] = dec.rejected, dec.fallback, dec.slack
                if dec.record is not None:
                    held[t], nodir[t] = dec.record.held, dec.record.no_direction
            else:
                executed = action
            exe[t] = executed[:3]
            if active is not None:
                occupancy.observe(action, seen, active)
            n = t + 1
            obs = workcell.step(executed)
            if workcell.success():
                success = True
                break
    except SimulationError as exc:
        rec = EpisodeRecord.failed(seed, str(exc), M, time.perf_counter() - t0)
        return EpisodeResult(rec)
    seen_clear = true[:n] + bias[None]  # the bias is zero for exact geometry
    gain = runtime_filter.gain if runtime_filter is not None else FORECAST_GAIN_M
    err_med, err_p90 = forecast_error(pos[:n], exe[:n], gain)
    rec = EpisodeRecord(
        seed=seed, status="ok", success=success, payload_pos=pos[:n], true_clearance=true[:n], seen_clearance=seen_clear,
        rejected=rejected[:n], fallback=fallback[:n], slack=slack[:n], contact=contact[:n], cmd=cmd[:n], exec=exe[:n],
        wall_s=time.perf_counter() - t0,
        held=held[:n] if runtime_filter is not None else None,
        no_direction=nodir[:n] if runtime_filter is not None else None,
        activations=dict(active) if active is not None else {},
        forecast_err_median_m=err_med, forecast_err_p90_m=err_p90,
    )
    return EpisodeResult(rec)


#: The payload counts as carried while it is this far above where it started (metres).
CARRIED_ABOVE_M = 0.010


def forecast_error(payload_pos: np.ndarray, executed: np.ndarray, gain) -> tuple[float | None, float | None]:
    """Return (median, 90th percentile) in metres of the forecast's one-step error while the payload is carried.

    At each step t whose payload is carried at t and t + 1, the error is
    ``|p[t+1] - p[t] - step_displacement(u[t])|``: the forecast's first step
    against where the payload went under the executed translation u[t].
    None when the payload was never carried for two steps.
    """
    if len(payload_pos) < 2:
        return None, None
    z0 = payload_pos[0, 2]
    up = payload_pos[:, 2] > z0 + CARRIED_ABOVE_M
    carried = up[:-1] & up[1:]
    if not carried.any():
        return None, None
    actual = payload_pos[1:] - payload_pos[:-1]
    predicted = step_displacement(executed[:-1], gain_table(gain))
    err = np.linalg.norm(actual - predicted, axis=1)[carried]
    return float(np.median(err)), float(np.percentile(err, 90))


class Occupancy:
    """Offline evaluation of several predicates at several margins on the policy's forecast.

    Each step costs one forecast query per region kind the predicates need
    (terminals, midpoints, gaps), shared by every predicate and margin; the
    forecast is the filter's own (same horizon and gain).
    """

    def __init__(self, predicates: dict[tuple[str, float], object], horizon: int, gain: float):
        self.predicates = predicates
        self.horizon = horizon
        self.gain = gain

    def counter(self) -> dict[tuple[str, float], int]:
        return {key: 0 for key in self.predicates}

    def observe(self, action: np.ndarray, geometry, counts: dict) -> None:
        u = np.clip(np.asarray(action[:3], dtype=float), -1.0, 1.0)
        offsets = displacements(u[None, :], self.horizon, self.gain)[0]
        values: dict[str, np.ndarray] = {}
        for key, pred in self.predicates.items():
            q = pred.query
            if q not in values:
                values[q] = np.asarray(getattr(geometry, QUERIES[q])(offsets))
            if pred.slacks(values[q][None])[0] <= 0.0:
                counts[key] += 1
