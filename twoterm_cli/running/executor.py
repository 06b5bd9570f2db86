"""The executor seam: submit seed tasks (a seed and the arms that share it), receive records.

Episodes are independent given (arm, seed), and arms of one command share
seeds, so the unit of work is one seed with all its arms that share an
unfiltered episode (:class:`SeedTask`). A pool of worker processes, each
owning its simulators, runs them; the caller (the store's single writer)
receives finished records as they complete. A Ray or other multi-machine
executor only has to offer the same ``run``.
"""

from __future__ import annotations

import ctypes
import gc
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Iterable, Iterator

from threadpoolctl import threadpool_limits

from ..arms import ArmConfig
from ..rollout.episodes import EpisodeResult, run_episode


@dataclass(frozen=True)
class SeedTask:
    """One seed of a group of arms that share their unfiltered episode; the unit of work.

    The arms hold everything that decides their episodes; they must agree on
    :meth:`ArmConfig.trunk_key` (workcell, policy, step cap, backend). With
    ``share`` each distinct prefix of executed actions is simulated once: the
    unfiltered trunk, and branches where arms' actions part
    (:mod:`twoterm_cli.rollout.sharing`); without it,
    or where branching cannot be exact, every arm runs from scratch. Both give
    the same records.
    """

    seed: int
    arms: tuple[ArmConfig, ...]
    policy_options: tuple = ()
    share: bool = True

    def __post_init__(self) -> None:
        if not self.arms:
            raise ValueError("a seed task needs at least one arm")
        if len({a.trunk_key() for a in self.arms}) != 1:
            raise ValueError("the arms of one seed task must share workcell, policy, step cap and backend")


def group_by_trunk(arms: Iterable[ArmConfig]) -> list[list[ArmConfig]]:
    """Return the arms grouped by the unfiltered episode they share, in first-seen order."""
    groups: dict[tuple, list[ArmConfig]] = {}
    for a in arms:
        groups.setdefault(a.trunk_key(), []).append(a)
    return list(groups.values())


#: Simulators a worker keeps built at once. Each reserves about 2.5 GB of
#: address space (robosuite's MjData arena and the geometry's scratch copy,
#: mostly never touched), and the kernel refuses a fork from a process whose
#: private writable mappings exceed RAM: a worker that kept every workcell of
#: the paper study could no longer branch, and ran those seeds from scratch.
#: Tasks come grouped by workcell, so two cost one rebuild per group change.
MAX_WORKCELLS = 2


class WorkerState:
    """Simulators and policies a worker keeps between episodes (one per workcell, policy).

    At most ``max_workcells`` simulators stay built, the least recently used
    closed first; a rebuilt one gives the same episodes (every episode starts
    from a reset).
    """

    def __init__(self, max_workcells: int = MAX_WORKCELLS) -> None:
        if max_workcells < 1:
            raise ValueError(f"max_workcells must be >= 1, got {max_workcells!r}")
        self.max_workcells = max_workcells
        self.workcells: OrderedDict = OrderedDict()
        self.policies: dict = {}

    def _workcell(self, key, build):
        if key in self.workcells:
            self.workcells.move_to_end(key)
            return self.workcells[key]
        while len(self.workcells) >= self.max_workcells:
            _, old = self.workcells.popitem(last=False)
            old.close()
            del old
            gc.collect()  # robosuite's objects hold cycles: free the arenas now, before the next fork
        self.workcells[key] = wc = build()
        return wc

    def run(self, task: SeedTask) -> list[tuple[ArmConfig, EpisodeResult]]:
        """Return each arm's episode at the task's seed."""
        from ..policies.registry import make_policy
        from .build import make_filter, make_noise, make_occupancy
        from ..rollout.sharing import ArmRun, BranchFailed, can_share, run_shared
        from ..workcells.env import Workcell
        from ..workcells.spec import WorkcellSpec, load

        arm = task.arms[0]
        opts = dict(task.policy_options)
        # The arm's stored workcell content, not today's file: an edited file is another arm.
        spec = WorkcellSpec.from_data(arm.workcell_spec) if arm.workcell_spec else load(arm.workcell)
        # A plain `bc` means the checkpoint of the workcell's task: the digest tells two apart.
        pkey = (arm.policy, arm.policy_digest, task.policy_options)
        if pkey not in self.policies:
            self.policies[pkey] = make_policy(arm.policy, spec, **opts)
        policy = self.policies[pkey]
        wkey = (arm.workcell_digest or arm.workcell, bool(policy.needs_image), arm.backend)

        def build():
            return Workcell(spec, camera=policy.needs_image, backend=arm.backend)

        wc, instruction = self._workcell(wkey, build), opts.get("instruction")
        if task.share and len(task.arms) > 1 and can_share(policy):
            runs = [ArmRun(a.config_hash, make_filter(a), make_noise(a), make_occupancy(a)) for a in task.arms]
            try:
                shared = run_shared(wc, policy, task.seed, runs, instruction=instruction, max_steps=arm.max_steps)
                return [(a, shared[a.config_hash]) for a in task.arms]
            except BranchFailed:
                pass  # no branch process (the kernel refused a fork, or one died): the same records from scratch
        return [(a, run_episode(wc, policy, task.seed, make_filter(a), make_noise(a), instruction=instruction,
                                max_steps=a.max_steps, occupancy=make_occupancy(a))) for a in task.arms]


_STATE: WorkerState | None = None


class WorkerDied(RuntimeError):
    """A worker process died (killed or crashed); episodes it was running are lost, finished ones are not."""


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent(parent: int) -> None:
    # A worker whose parent was killed (SIGKILL, the OOM killer) would block
    # on its task pipe forever. Linux kills it when the parent goes; note the
    # "parent" is the thread that forked the worker, here the caller's thread,
    # which lives as long as the pool. Elsewhere a watchdog thread polls.
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    # The parent may have died before prctl took effect.
    if os.getppid() != parent:
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), name="twoterm-parent-watch", daemon=True).start()


def _watch_parent(parent: int, every_s: float = 1.0) -> None:
    while True:
        time.sleep(every_s)
        if os.getppid() != parent:
            os._exit(1)


def worker_init(parent: int | None = None) -> None:
    """Initialise a worker process: its own simulator cache; it exits if ``parent`` dies; signals are left to the parent."""
    global _STATE
    if parent is not None:
        _die_with_parent(parent)
    _STATE = WorkerState()
    # The parent saves what finished and stops the workers (Ctrl-C, or
    # SIGTERM sent to the whole process group).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # One simulator per process: keep BLAS from oversubscribing the cores. numpy
    # is already loaded here (the worker was forked), so the environment
    # variable would come too late; threadpoolctl limits the loaded pools.
    threadpool_limits(1)


def run_task_in_worker(task: SeedTask) -> list[tuple[ArmConfig, EpisodeResult]]:
    """Run one task in a worker process initialised by :func:`worker_init`."""
    return _STATE.run(task)


def default_workers() -> int:
    """Return the number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class LocalExecutor:
    """Run episodes in this process (workers=1) or in a pool of worker processes on this machine."""

    def __init__(self, workers: int = 1):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        self.workers = workers

    def run(self, tasks: Iterable[SeedTask]) -> Iterator[tuple[SeedTask, ArmConfig, EpisodeResult]]:
        """Yield (task, arm, result) as seed tasks finish (any order with several workers).

        Raises WorkerDied if a worker process dies; closing the generator
        (or Ctrl-C in the caller) stops the workers.
        """
        tasks = list(tasks)
        if not tasks:
            return
        if self.workers == 1 or len(tasks) == 1:
            # In-process, with BLAS held to one thread as in a worker (worker_init): left alone, OpenBLAS
            # spins a thread per core for a policy's small products, and the run spends as much time in the
            # kernel as in Python (measured: 262 s system against 292 s user on a 192-episode BC reach).
            state = WorkerState()
            with threadpool_limits(1):
                for t in tasks:
                    for arm, res in state.run(t):
                        yield t, arm, res
            return
        # fork: workers start fast and the parent holds no simulator to inherit.
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        pool = ProcessPoolExecutor(min(self.workers, len(tasks)), mp_context=ctx, initializer=worker_init, initargs=(os.getpid(),))
        try:
            futures = {pool.submit(run_task_in_worker, t): t for t in tasks}
            for fut in as_completed(futures):
                for arm, res in fut.result():
                    yield futures[fut], arm, res
        except BrokenProcessPool:
            raise WorkerDied("a worker process died") from None
        finally:
            # SIGKILL: workers ignore SIGTERM, and a worker mid-episode has nothing to save.
            for p in list((getattr(pool, "_processes", None) or {}).values()):
                p.kill()
            pool.shutdown(wait=True, cancel_futures=True)
