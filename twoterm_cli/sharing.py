"""Counterfactual prefix sharing: one unfiltered trunk per seed, each filtered arm branched at its first rejection.

Arms of one command share seeds, and a filtered arm's episode is identical
to the unfiltered one until its filter first rejects a command. So the
trunk runs the unfiltered episode once and, at every step, asks every
pending arm's filter for its slack on that state (its own predicate, margin,
horizon and sensing bias). An arm that never rejects inherits the trunk with
its own slack column. An arm whose first rejection is at step k continues
from the trunk's state at step k, with its filter active, and the trunk
then goes on from that same state.

How a branch gets the state at step k (everything that decides the future):

- **Restore, in process** (the lean backend, the default). Everything a lean
  control step reads or writes is the MjData, the lean controller's goal and
  gripper state, and two step counters; with the policy's state (its phase,
  random generator) that is the whole future. :meth:`Workcell.restoring`
  copies all of it aside (``mj_copyData``: the derived kinematics, contacts
  and constraint arrays too, not only the integration state), the branch
  runs, and the copy is put back. That costs well under a millisecond,
  where a fork of a process holding a simulator costs about 40 ms (copying
  and then tearing down the page tables of some 600 MB), once per branch.
- **Fork** (the robosuite backend, and any workcell or policy that cannot
  restore). robosuite's ``env.step`` also moves its controllers,
  interpolators and observable buffers; a child made by ``os.fork()`` has
  all of it, exactly, by construction, where an explicit snapshot would have
  to name every piece of robosuite's internals and stay right as they
  change. The trunk waits for each child, so one process runs at a time and
  memory stays one copy-on-write child deep. POSIX only.

Either way only state-only episodes share: a GL or CUDA context neither
survives a fork nor is part of a restorable state, so policies that need
camera images run every arm from scratch (:func:`can_share`).

The result is bit-identical to running every arm from scratch (every stored
column but wall-clock time): the trunk executes the same actions the
filtered arm would have executed while it admitted them, and the child
continues through the same step function, :func:`episodes.continue_episode`.
"""

from __future__ import annotations

import copy
import os
import pickle
import signal
import time
from dataclasses import dataclass
from typing import Hashable

import numpy as np

from .control import FORECAST_GAIN_M
from .episodes import EpisodeResult, Occupancy, StepLog, continue_episode, seen_geometry, start_episode
from .filter import RuntimeFilter
from .filter._validate import action as _validate_action
from .records import EpisodeRecord
from .sensing import SensingNoise
from .workcells.env import SimulationError, Workcell


class BranchFailed(RuntimeError):
    """A branch process could not be started, or died before handing back its episode.

    The caller runs the seed's arms from scratch instead: sharing is only a
    faster way to the same records, so giving it up changes nothing but time.
    """


#: Tries and first pause (s, doubled each time) for a fork the kernel refuses
#: for the moment (EAGAIN, ENOMEM: another process's peak, a process limit).
FORK_TRIES, FORK_PAUSE_S = 4, 0.25


def _fork() -> int:
    pause = FORK_PAUSE_S
    for attempt in range(FORK_TRIES):
        try:
            return os.fork()
        except OSError as exc:
            if attempt == FORK_TRIES - 1:
                raise BranchFailed(f"cannot start a branch process: {exc}") from exc
            time.sleep(pause)
            pause *= 2
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class ArmRun:
    """One arm of a shared seed: its key, filter (None: unfiltered), sensing noise and offline occupancy."""

    key: Hashable
    runtime_filter: RuntimeFilter | None = None
    noise: SensingNoise = SensingNoise()
    occupancy: Occupancy | None = None


def branch_mode(workcell: Workcell, policy) -> str:
    """Return how branches of ``workcell`` and ``policy`` get the trunk's state: ``"restore"`` or ``"fork"``."""
    if workcell.can_restore and callable(getattr(policy, "get_state", None)) and callable(getattr(policy, "set_state", None)):
        return "restore"
    return "fork"


def can_share(policy) -> bool:
    """Return whether episodes of ``policy`` can be branched by fork (POSIX, no rendering context)."""
    return hasattr(os, "fork") and not getattr(policy, "needs_image", False)


def run_shared(workcell: Workcell, policy, seed: int, runs: list[ArmRun], instruction: str | None = None,
               max_steps: int | None = None) -> dict[Hashable, EpisodeResult]:
    """Return every arm's episode at ``seed``, simulating the shared prefix once.

    ``runs`` may hold any number of unfiltered arms (they are the trunk) and
    filtered arms; all must share the workcell, policy and step cap.
    """
    t0 = time.perf_counter()
    M = len(workcell.spec.modules)
    results: dict[Hashable, EpisodeResult] = {}

    def failed(keys, exc):
        for k in keys:
            results[k] = EpisodeResult(EpisodeRecord.failed(seed, str(exc), M, time.perf_counter() - t0))

    try:
        start = start_episode(workcell, policy, seed, instruction, max_steps)
    except SimulationError as exc:
        failed([r.key for r in runs], exc)
        return results
    steps = start.steps
    seen, bias = {}, {}
    for r in runs:
        seen[r.key], bias[r.key] = seen_geometry(workcell, r.noise, seed)
    trunk = StepLog(steps, M, filtered=False)
    pending = [r for r in runs if r.runtime_filter is not None]
    unfiltered = [r for r in runs if r.runtime_filter is None]
    slack = {r.key: np.full(steps, np.nan) for r in pending}
    counts = {r.key: r.occupancy.counter() for r in unfiltered if r.occupancy is not None}
    geo, obs, success = workcell.geometry, start.obs, False
    branch = _branch_here if branch_mode(workcell, policy) == "restore" else _branch
    # Pending arms whose forecasts ask the same geometry the same query (margins of one
    # predicate family, fallbacks of one predicate) share one forecast per step: the slack
    # each computes from it is what RuntimeFilter.slack would return.
    oracles = {r.key: r.runtime_filter.oracle(seen[r.key]) for r in pending}
    try:
        for t in range(steps):
            action = np.asarray(policy.act(obs), dtype=float)
            trunk.scene(t, obs, geo, action)
            still, forecasts = [], {}
            u = _validate_action(action)[None, :3] if pending else None
            for r in pending:
                o = oracles[r.key]
                values = forecasts.get(o.forecast_key)
                if values is None:
                    values = forecasts[o.forecast_key] = o.forecast(u)
                s = float(o.slacks_of(values)[0])
                if s > 0.0:
                    slack[r.key][t] = s
                    still.append(r)
                else:
                    results[r.key] = branch(workcell, policy, obs, action, trunk, slack[r.key], t, steps, r,
                                             seen[r.key], bias[r.key], seed, t0)
            pending = still
            trunk.decision(t, action, None)
            for r in unfiltered:
                if r.occupancy is not None:
                    r.occupancy.observe(action, seen[r.key], counts[r.key])
            obs = workcell.step(action)
            if workcell.success():
                success = True
                break
    except SimulationError as exc:
        failed([r.key for r in unfiltered + pending], exc)
        return results
    wall = time.perf_counter() - t0
    for r in unfiltered:
        results[r.key] = EpisodeResult(trunk.to_record(seed, success, bias[r.key], FORECAST_GAIN_M, wall, counts.get(r.key)))
    for r in pending:  # never rejected: the trunk is their episode
        log = StepLog(steps, M, filtered=True)
        log.copy_prefix(trunk, trunk.n)
        log.slack[:trunk.n] = slack[r.key][:trunk.n]
        results[r.key] = EpisodeResult(log.to_record(seed, success, bias[r.key], r.runtime_filter.gain, wall,
                                                     inherited_steps=trunk.n))
    return results


def _finish(workcell, policy, obs, action, trunk: StepLog, slack_col: np.ndarray, t: int, steps: int, r: ArmRun,
            seen, bias, seed: int, t0: float) -> EpisodeRecord:
    """Run arm ``r`` on from the live state at step ``t`` (its first rejection, of ``action``); return its record."""
    M = trunk.true.shape[1]
    log = StepLog(steps, M, filtered=True)
    log.copy_prefix(trunk, t)
    log.slack[:t] = slack_col[:t]
    try:
        success = continue_episode(workcell, policy, obs, log, t, steps, r.runtime_filter, seen, action=action)
        return log.to_record(seed, success, bias, r.runtime_filter.gain, time.perf_counter() - t0, inherited_steps=t)
    except SimulationError as exc:
        return EpisodeRecord.failed(seed, str(exc), M, time.perf_counter() - t0)


def _branch_here(workcell, policy, obs, action, trunk: StepLog, slack_col: np.ndarray, t: int, steps: int, r: ArmRun,
                 seen, bias, seed: int, t0: float) -> EpisodeResult:
    """Continue arm ``r`` from the trunk's state at step ``t`` in this process, then put that state back."""
    # The policy has already acted at step t; its state after that act is what the branch and the trunk go on from.
    saved = copy.deepcopy(policy.get_state())
    try:
        with workcell.restoring():
            return EpisodeResult(_finish(workcell, policy, obs, action, trunk, slack_col, t, steps, r, seen, bias, seed, t0))
    finally:
        policy.set_state(copy.deepcopy(saved))


def _branch(workcell, policy, obs, action, trunk: StepLog, slack_col: np.ndarray, t: int, steps: int, r: ArmRun,
            seen, bias, seed: int, t0: float) -> EpisodeResult:
    """Continue arm ``r`` from the trunk's state at step ``t`` (where it first rejected) in a forked child."""
    read_fd, write_fd = os.pipe()
    try:
        pid = _fork()
    except BranchFailed:
        os.close(read_fd)
        os.close(write_fd)
        raise
    if pid == 0:  # the child: finish the arm's episode, hand it back, never return
        try:
            os.close(read_fd)
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # the trunk's process handles Ctrl-C
            _die_with_parent()
            rec = _finish(workcell, policy, obs, action, trunk, slack_col, t, steps, r, seen, bias, seed, t0)
            data = memoryview(pickle.dumps(rec, protocol=pickle.HIGHEST_PROTOCOL))
            while data:
                data = data[os.write(write_fd, data):]
        except BaseException:  # noqa: BLE001 - the parent sees the missing record and says so
            pass
        finally:
            os._exit(0)
    os.close(write_fd)
    chunks = []
    try:
        while True:
            chunk = os.read(read_fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    except BaseException:
        os.kill(pid, signal.SIGKILL)
        raise
    finally:
        os.close(read_fd)
        os.waitpid(pid, 0)
    if not chunks:
        raise BranchFailed(f"seed {seed}: the branch process for an arm died at step {t}")
    return EpisodeResult(pickle.loads(b"".join(chunks)))


def _die_with_parent() -> None:
    # A branch must not outlive the worker that forked it (Linux: parent-death signal).
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
