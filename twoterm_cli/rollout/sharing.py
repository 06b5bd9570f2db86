"""Counterfactual prefix sharing: one unfiltered trunk per seed, each filtered arm branched where it diverges.

Arms of one command share seeds, and a filtered arm's episode is identical
to the unfiltered one until its filter first changes a command. So the
trunk runs the unfiltered episode once and, at every step, asks every arm
riding on it for its decision on that state (its own predicate, margin,
horizon and sensing bias). An arm that never rejects inherits the trunk with
its own slack column.

The same holds between filtered arms: two arms whose filters execute the
same action (bit for bit) at every step so far are at the same state, and
so are conjunctive 20 mm and composite 20/5 mm through a retreat as long as
the 5 mm floor does not bind. So a run is a tree of *groups*: the arms of a
group ride one simulation, each recording its own decision columns, and at
a step where their executed actions differ the group splits by executed
action. The class of the group's first arm goes on in place; every other
class continues from that step's state as a group of its own, led by its
first arm, and may split again. Each distinct executed-action prefix is
simulated once.

How a branch gets the state at step k (everything that decides the future):

- **Restore, in process** (the lean backend, the default). Everything a lean
  control step reads or writes is the MjData, the lean controller's goal and
  gripper state (with robosuite's observable sampling clock and the values
  it last sampled), and two step counters; with the policy's state (its
  phase, random generator) that is the whole future, in the home-built and
  the LIBERO workcells alike (LIBERO's per-step ``_post_process`` only
  redraws a stove's burner from its joint). :meth:`Workcell.restoring`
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
  change. The parent waits for each child, so one process runs at a time
  and memory stays one copy-on-write child per level of the tree. POSIX only.

Either way only state-only episodes share: a GL or CUDA context neither
survives a fork nor is part of a restorable state, so policies that need
camera images run every arm from scratch (:func:`can_share`).

The result is bit-identical to running every arm from scratch (every stored
column but wall-clock time and the inherited-step count): each arm's filter
decides on the very state it would have reached alone, and a group only
executes an action that every one of its arms executes. An arm's
``inherited_steps`` counts the steps of its record simulated before it led
a group (all of them for an arm that only ever rode).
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

from ..control import FORECAST_GAIN_M
from .episodes import EpisodeResult, Occupancy, StepLog, seen_geometry, start_episode
from ..filter import RuntimeFilter
from ..filter._validate import action as _validate_action
from .records import EpisodeRecord
from ..providers.sensing import SensingNoise
from ..workcells.env import SimulationError, Workcell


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
    """Return every arm's episode at ``seed``, simulating each distinct prefix once.

    ``runs`` may hold any number of unfiltered arms (they lead the trunk)
    and filtered arms; all must share the workcell, policy and step cap.
    """
    t0 = time.perf_counter()
    M = len(workcell.spec.modules)
    results: dict[Hashable, EpisodeResult] = {}
    try:
        start = start_episode(workcell, policy, seed, instruction, max_steps)
    except SimulationError as exc:
        for r in runs:
            results[r.key] = EpisodeResult(EpisodeRecord.failed(seed, str(exc), M, time.perf_counter() - t0))
        return results
    steps = start.steps
    members = []
    for r in sorted(runs, key=lambda r: r.runtime_filter is not None):  # an unfiltered arm leads the trunk
        seen, bias = seen_geometry(workcell, r.noise, seed)
        members.append(_Member(r, seen, bias, steps, M))
    members[0].led_from = 0
    run = _Run(workcell, policy, seed, steps, M, t0, results, branch_mode(workcell, policy))
    run.follow(members, StepLog(steps, M, filtered=False), 0, start.obs)
    return results


class _Member:
    """One arm in a group: its filter, what it sees, and its own record of decisions."""

    __slots__ = ("run", "seen", "bias", "oracle", "log", "counts", "led_from")

    def __init__(self, run: ArmRun, seen, bias, steps: int, modules: int):
        self.run, self.seen, self.bias = run, seen, bias
        f = run.runtime_filter
        self.oracle = f.oracle(seen) if f is not None else None
        self.log = StepLog(steps, modules, filtered=f is not None)  # decision and exec columns; the scene is the group's
        self.counts = run.occupancy.counter() if run.occupancy is not None else None
        self.led_from: int | None = None  # the step from which this arm led a group (simulated steps)

    def decide(self, action: np.ndarray, u: np.ndarray, forecasts: dict):
        """Return (executed action, decision) of this arm's filter for the policy's ``action`` (``u``: its translation)."""
        f = self.run.runtime_filter
        if f is None:
            return action, None
        # Arms whose oracles forecast alike (same geometry, query, horizon, gain: the margins of
        # one predicate family, the fallbacks of one predicate) share one forecast per step; the
        # slack each computes from it is what RuntimeFilter.step would compute first.
        o = self.oracle
        values = forecasts.get(o.forecast_key)
        if values is None:
            values = forecasts[o.forecast_key] = o.forecast(u)
        return f.step(action, self.seen, slack=float(o.slacks_of(values)[0]))


class _Run:
    """One seed's tree of groups: each group simulates one executed-action prefix for the arms that share it."""

    def __init__(self, workcell, policy, seed, steps, M, t0, results, mode):
        self.workcell, self.policy, self.seed, self.steps, self.M, self.t0 = workcell, policy, seed, steps, M, t0
        self.results, self.mode = results, mode

    def follow(self, members: list[_Member], scene: StepLog, t: int, obs, executed: np.ndarray | None = None) -> None:
        """Run ``members`` (at one state, the scene recorded up to ``t``) to the end of the episode.

        With ``executed``, step ``t`` is already decided for every member
        (the split that made this group): it only remains to execute it.
        """
        wc, policy, geo = self.workcell, self.policy, self.workcell.geometry
        success = False
        filtered = any(m.run.runtime_filter is not None for m in members)
        try:
            for t in range(t, self.steps):
                if executed is None:
                    action = np.asarray(policy.act(obs), dtype=float)
                    scene.scene(t, obs, geo, action)
                    u = _validate_action(action)[None, :3] if filtered else None  # as RuntimeFilter.step validates
                    forecasts, classes = {}, {}
                    for m in members:
                        ex, dec = m.decide(action, u, forecasts)
                        m.log.decision(t, ex, dec)
                        if m.counts is not None:
                            m.run.occupancy.observe(action, m.seen, m.counts)
                        classes.setdefault(ex.tobytes(), (ex, []))[1].append(m)
                    ex, members = classes.pop(next(iter(classes)))  # the first arm's class goes on here
                    if classes:
                        filtered = any(m.run.runtime_filter is not None for m in members)
                    for other_ex, group in classes.values():
                        group[0].led_from = t
                        self.branch(group, scene, t, obs, other_ex)
                    executed = ex
                scene.n = t + 1
                obs = wc.step(executed)
                executed = None
                if wc.success():
                    success = True
                    break
        except SimulationError as exc:
            for m in members:
                self.results[m.run.key] = EpisodeResult(
                    EpisodeRecord.failed(self.seed, str(exc), self.M, time.perf_counter() - self.t0))
            return
        wall = time.perf_counter() - self.t0
        n = scene.n
        for m in members:
            log, f = m.log, m.run.runtime_filter
            for name in ("pos", "true", "contact", "cmd"):
                getattr(log, name)[:n] = getattr(scene, name)[:n]
            gain = f.gain if f is not None else FORECAST_GAIN_M
            inherited = n if m.led_from is None else m.led_from
            self.results[m.run.key] = EpisodeResult(log.to_record(
                self.seed, success, m.bias, gain, wall, m.counts, inherited_steps=inherited))

    def branch(self, group: list[_Member], scene: StepLog, t: int, obs, executed: np.ndarray) -> None:
        """Run ``group`` from the live state at step ``t`` (decided, to execute ``executed``), leaving that state as found."""
        sub = StepLog(self.steps, self.M, filtered=False)
        sub.copy_prefix(scene, t + 1)
        if self.mode == "restore":
            # The policy has already acted at step t; its state after that act is what both sides go on from.
            saved = copy.deepcopy(self.policy.get_state())
            try:
                with self.workcell.restoring():
                    self.follow(group, sub, t, obs, executed)
            finally:
                self.policy.set_state(copy.deepcopy(saved))
            return
        got = _in_child(lambda: self._child(group, sub, t, obs, executed), self.seed, t)
        self.results.update(got)

    def _child(self, group, sub, t, obs, executed) -> dict:
        self.results = {}
        self.follow(group, sub, t, obs, executed)
        return self.results


def _in_child(work, seed: int, t: int) -> dict:
    """Return ``work()`` computed in a forked child (its whole world copied at this moment)."""
    read_fd, write_fd = os.pipe()
    try:
        pid = _fork()
    except BranchFailed:
        os.close(read_fd)
        os.close(write_fd)
        raise
    if pid == 0:  # the child: do the work, hand back its result, never return
        try:
            os.close(read_fd)
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # the trunk's process handles Ctrl-C
            _die_with_parent()
            data = memoryview(pickle.dumps(work(), protocol=pickle.HIGHEST_PROTOCOL))
            while data:
                data = data[os.write(write_fd, data):]
        except BaseException:  # noqa: BLE001 - the parent sees the missing result and says so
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
    return pickle.loads(b"".join(chunks))


def _die_with_parent() -> None:
    # A branch must not outlive the worker that forked it (Linux: parent-death signal).
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
