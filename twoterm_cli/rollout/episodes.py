"""The rollout loop: policy -> optional runtime filter -> workcell, scored on true geometry.

Each control step reads as the paper's protocol: the policy proposes u, the
filter forecasts it and admits it or runs its fallback, the workcell steps,
and the step is scored on true geometry. :class:`StepLog` holds the per-step
record; :func:`run_episode` runs one arm from scratch, and
:mod:`twoterm_cli.rollout.sharing` runs many arms of one seed, each distinct prefix
once, through the same StepLog and filter calls in the same order (its
tests compare the two, column by column).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..control import FORECAST_GAIN_M
from ..filter import RuntimeFilter, displacements
from ..filter.forecast import gain_table, step_displacement
from .records import EpisodeRecord
from ..seeds import LAYOUT_STREAM, NOISE_STREAM, episode_rng
from ..providers.sensing import BiasedGeometry, SensingNoise
from ..workcells.env import SimulationError, Workcell

#: The payload counts as carried while it is this far above where it started (metres).
CARRIED_ABOVE_M = 0.010


@dataclass
class EpisodeResult:
    """An episode record (kept as a type of its own so results can grow summaries)."""

    record: EpisodeRecord


class StepLog:
    """The per-step record of one episode, preallocated for ``steps`` control steps of ``modules`` pairs."""

    def __init__(self, steps: int, modules: int, filtered: bool):
        self.filtered = filtered
        self.pos = np.zeros((steps, 3))
        self.true = np.zeros((steps, modules, 2))
        self.rejected = np.zeros(steps, dtype=bool)
        self.fallback = np.empty(steps, dtype=object)
        self.slack = np.full(steps, np.nan)
        self.contact = np.zeros(steps, dtype=bool)
        self.cmd = np.zeros((steps, 3))
        self.exec = np.zeros((steps, 3))
        self.held = np.zeros(steps, dtype=bool)
        self.nodir = np.zeros(steps, dtype=bool)
        self.n = 0  # steps recorded

    def scene(self, t: int, obs, geometry, action: np.ndarray) -> None:
        """Record what the step's decision is made on: payload, true clearances, contact, the command."""
        self.pos[t] = obs.payload_pos
        self.true[t] = geometry.true_terminal_clearances()
        self.contact[t] = geometry.in_contact()
        self.cmd[t] = action[:3]

    def decision(self, t: int, executed: np.ndarray, dec) -> None:
        """Record the filter's decision (``dec`` None when no filter ran) and the executed translation."""
        if dec is not None:
            self.rejected[t], self.fallback[t], self.slack[t] = dec.rejected, dec.fallback, dec.slack
            if dec.record is not None:
                self.held[t], self.nodir[t] = dec.record.held, dec.record.no_direction
        self.exec[t] = executed[:3]
        self.n = t + 1

    def copy_prefix(self, other: "StepLog", t: int) -> None:
        """Copy the first ``t`` steps' shared columns (scene and execution) from ``other``."""
        for name in ("pos", "true", "contact", "cmd", "exec"):
            getattr(self, name)[:t] = getattr(other, name)[:t]
        self.n = t

    def to_record(self, seed: int, success: bool, bias: np.ndarray, gain, wall_s: float,
                  activations: dict | None = None, inherited_steps: int = 0) -> EpisodeRecord:
        """Return the episode record of the first ``n`` steps."""
        n = self.n
        err_med, err_p90 = forecast_error(self.pos[:n], self.exec[:n], gain)
        return EpisodeRecord(
            seed=seed, status="ok", success=success, payload_pos=self.pos[:n], true_clearance=self.true[:n],
            seen_clearance=self.true[:n] + bias[None],  # the bias is zero for exact geometry
            rejected=self.rejected[:n], fallback=self.fallback[:n], slack=self.slack[:n], contact=self.contact[:n],
            cmd=self.cmd[:n], exec=self.exec[:n], wall_s=wall_s,
            held=self.held[:n] if self.filtered else None, no_direction=self.nodir[:n] if self.filtered else None,
            activations=dict(activations) if activations else {},
            forecast_err_median_m=err_med, forecast_err_p90_m=err_p90, inherited_steps=inherited_steps,
        )


@dataclass
class EpisodeStart:
    """An episode after reset and settling: the first observation and what the episode needs to go on."""

    obs: object
    steps: int
    modules: int


def start_episode(workcell: Workcell, policy, seed: int, instruction: str | None, max_steps: int | None) -> EpisodeStart:
    """Reset the workcell and the policy for ``seed`` and run the policy's settle steps."""
    spec = workcell.spec
    bind = getattr(policy, "bind", None)
    if bind is not None:  # a policy whose defaults come from the workcell (OpenVLA in a LIBERO scene)
        bind(spec)
    steps = spec.max_steps if max_steps is None else min(max_steps, spec.max_steps)
    if getattr(policy, "step_budget", None):
        steps = min(steps, policy.step_budget)
    obs = workcell.reset(seed, episode_rng(seed, LAYOUT_STREAM))
    policy.reset(seed, instruction or spec.instruction)
    hold = np.zeros(workcell.action_dim)
    hold[-1] = -1.0
    for _ in range(getattr(policy, "settle_steps", 0)):
        obs = workcell.step(hold)
    return EpisodeStart(obs, steps, len(spec.modules))


def seen_geometry(workcell: Workcell, noise: SensingNoise, seed: int):
    """Return (the geometry the filter sees, the episode's (M, 2) sensing bias)."""
    bias = noise.draw(episode_rng(seed, NOISE_STREAM), len(workcell.spec.modules))
    geo = workcell.geometry
    return (BiasedGeometry(geo, bias) if noise.kind != "none" else geo), bias


def continue_episode(workcell: Workcell, policy, obs, log: StepLog, t: int, steps: int,
                     runtime_filter: RuntimeFilter | None, seen, action: np.ndarray | None = None,
                     occupancy: "Occupancy | None" = None, counts: dict | None = None) -> bool:
    """Run control steps t..steps-1 (the first with ``action`` if given); return whether the task succeeded.

    Raises SimulationError if the physics fails; ``log`` holds the steps so far.
    """
    geo = workcell.geometry
    for t in range(t, steps):
        if action is None:
            action = np.asarray(policy.act(obs), dtype=float)
        log.scene(t, obs, geo, action)
        if runtime_filter is not None:
            executed, dec = runtime_filter.step(action, seen)
        else:
            executed, dec = action, None
        log.decision(t, executed, dec)
        if occupancy is not None:
            occupancy.observe(action, seen, counts)
        obs = workcell.step(executed)
        action = None
        if workcell.success():
            return True
    return False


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
    M = len(workcell.spec.modules)
    try:
        start = start_episode(workcell, policy, seed, instruction, max_steps)
        seen, bias = seen_geometry(workcell, noise, seed)
        log = StepLog(start.steps, M, runtime_filter is not None)
        counts = occupancy.counter() if occupancy is not None else None
        success = continue_episode(workcell, policy, start.obs, log, 0, start.steps, runtime_filter, seen,
                                   occupancy=occupancy, counts=counts)
    except SimulationError as exc:
        return EpisodeResult(EpisodeRecord.failed(seed, str(exc), M, time.perf_counter() - t0))
    gain = runtime_filter.gain if runtime_filter is not None else FORECAST_GAIN_M
    return EpisodeResult(log.to_record(seed, success, bias, gain, time.perf_counter() - t0, counts))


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

    def __init__(self, predicates: dict[tuple[str, float], object], horizon: int, gain):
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
                values[q] = np.asarray(geometry.clearances(q, offsets))
            if pred.slacks(values[q][None])[0] <= 0.0:
                counts[key] += 1
