"""The Ray executor: the executor seam (submit seed tasks, receive records) on Ray actors, on one machine or many.

Each actor reserves one CPU and owns a :class:`~twoterm_cli.running.executor.WorkerState`
for its whole life, so a simulator is built once per actor and workcell (never
once per task: robosuite's construction costs seconds). The driver keeps a
bounded number of tasks in flight on each actor (one running, the next queued
on the actor, so an actor never waits for the driver) and yields records as
they arrive: the caller stays the store's single writer, exactly as with the
local pool. An actor that dies (killed, its node lost, out of memory) loses
only the tasks it held; they go back to the queue and run on another actor,
a fresh one taking the dead one's place. Ray is an optional extra, imported
only when this executor is asked for.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Iterable, Iterator

from ..arms import ArmConfig
from ..rollout.episodes import EpisodeResult
from ..errors import InputError
from .executor import SeedTask, WorkerDied

#: Tasks the driver keeps submitted to one actor at once: the one it runs and the next.
IN_FLIGHT_PER_ACTOR = 2
#: How often one task may lose its actor before the run stops (a task that kills every actor it meets).
MAX_TASK_LOSSES = 3
#: The rendering backend actors get when the driver's environment names none (headless EGL, as locally).
DEFAULT_MUJOCO_GL = "egl"


class RayUnavailable(InputError):
    """--executor ray was asked for without the ray extra installed."""


class RayStartError(InputError):
    """Ray could not be started, or the cluster at --ray-address could not be joined."""


def import_ray():
    """Return the ray module, or raise RayUnavailable naming the pip command."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--executor ray needs Ray: pip install 'twoterm[ray]' (or pip install 'ray>=2.9')") from None
    return ray


class EpisodeActor:
    """One Ray actor: a worker that keeps its simulators and policies between tasks."""

    def __init__(self) -> None:
        from threadpoolctl import threadpool_limits

        from .executor import WorkerState

        # One simulator per reserved CPU: keep BLAS from oversubscribing the node.
        threadpool_limits(1)
        self.state = WorkerState()

    def getenv(self, name: str) -> str | None:
        """Return the actor's environment variable ``name`` (what runtime_env set: MUJOCO_GL)."""
        return os.environ.get(name)

    def run(self, task: SeedTask) -> list[tuple[ArmConfig, EpisodeResult]]:
        return self.state.run(task)


def actor_env() -> dict[str, str]:
    """Return the environment variables every actor gets through runtime_env (set before robosuite is imported)."""
    env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL") or DEFAULT_MUJOCO_GL}
    for name in ("PYOPENGL_PLATFORM", "TWOTERM_ROBOSUITE_LOGS"):
        if os.environ.get(name):
            env[name] = os.environ[name]
    return env


class RayExecutor:
    """Run seed tasks on ``workers`` Ray actors (num_cpus=1 each); the caller receives the records.

    ``address`` None starts a private local Ray with ``num_cpus=workers``
    (shut down again when the run ends); ``"auto"`` or ``"host:port"`` joins a
    running cluster (``ray start --head`` / ``ray start --address=...``) and
    leaves it running. Where Ray is already initialised in this process (a
    notebook, the tests) its session is used as it is.
    """

    def __init__(self, workers: int = 1, address: str | None = None, in_flight: int = IN_FLIGHT_PER_ACTOR):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        if in_flight < 1:
            raise ValueError(f"in_flight must be >= 1, got {in_flight!r}")
        self.workers = workers
        self.address = address
        self.in_flight = in_flight
        self.ray = import_ray()
        self.actors: list = []  # the live actors of the current run
        self.load: dict = {}  # actor -> tasks it holds now (a test kills a busy one)
        self.reruns = 0  # tasks re-run after their actor died
        self._own_session = False

    # -- session -------------------------------------------------------------------
    def _start(self) -> None:
        ray = self.ray
        if ray.is_initialized():
            return
        # twoterm reports to no one on its user's behalf; a user who wants Ray's usage statistics sets it.
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            if self.address is None:
                ray.init(num_cpus=self.workers, **kw)
            else:
                ray.init(address=self.address, **kw)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"the Ray cluster at --ray-address {self.address}" if self.address else "a local Ray"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RayStartError(f"could not start or join {where}: {first}") from None
        self._own_session = True

    def _stop(self) -> None:
        for a in self.actors:
            try:
                self.ray.kill(a, no_restart=True)
            except Exception:  # an actor already gone; nothing to stop
                pass
        self.actors, self.load = [], {}
        if self._own_session:
            self.ray.shutdown()
            self._own_session = False

    def _new_actor(self):
        remote = self.ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(EpisodeActor)
        return remote.options(runtime_env={"env_vars": actor_env()}).remote()

    # -- running -------------------------------------------------------------------
    def run(self, tasks: Iterable[SeedTask]) -> Iterator[tuple[SeedTask, ArmConfig, EpisodeResult]]:
        """Yield (task, arm, result) as seed tasks finish, in any order.

        A task whose actor dies is run again on another actor (the run's
        records are those of an undisturbed run); one that loses
        :data:`MAX_TASK_LOSSES` actors raises WorkerDied. Closing the
        generator (or Ctrl-C in the caller) stops the actors.
        """
        ray = self.ray
        queue = deque(tasks)
        if not queue:
            return
        self._start()
        lost: dict[int, int] = {}  # index of a task in `order` -> actors it lost
        order = list(queue)
        index = {id(t): i for i, t in enumerate(order)}
        pending: dict = {}  # object ref -> (actor, task)
        try:
            # An actor takes a whole CPU; more actors than the session has CPUs would never be
            # scheduled and the tasks queued on them would wait forever.
            cpus = int(self.ray.cluster_resources().get("CPU", 0)) or self.workers
            self.actors = [self._new_actor() for _ in range(max(1, min(self.workers, len(queue), cpus)))]
            load = self.load = {a: 0 for a in self.actors}

            def fill() -> None:
                for a in self.actors:
                    while queue and load[a] < self.in_flight:
                        t = queue.popleft()
                        pending[a.run.remote(t)] = (a, t)
                        load[a] += 1

            fill()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                ref = done[0]
                actor, task = pending.pop(ref)
                load[actor] -= 1
                try:
                    results = ray.get(ref)
                except ray.exceptions.RayActorError:
                    self._lost(actor, task, queue, lost, index, pending, load)
                    fill()
                    continue
                except ray.exceptions.RayTaskError as exc:
                    # A bug in the episode code (simulation errors are recorded, not raised): its own traceback.
                    raise exc.as_instanceof_cause() from None
                fill()
                for arm, res in results:
                    yield task, arm, res
        finally:
            self._stop()

    def _lost(self, actor, task: SeedTask, queue: deque, lost: dict, index: dict, pending: dict, load: dict) -> None:
        """The actor holding ``task`` died: requeue its tasks first and put a fresh actor in its place."""
        mine = [task] + [t for r, (a, t) in list(pending.items()) if a is actor]
        for r in [r for r, (a, _) in pending.items() if a is actor]:
            del pending[r]
        n = lost[index[id(task)]] = lost.get(index[id(task)], 0) + 1
        if n >= MAX_TASK_LOSSES:
            raise WorkerDied(f"seed {task.seed} lost {n} Ray actors; stopping (is an episode crashing its process?)")
        # Earlier seeds first: they were submitted first.
        for t in sorted(mine, key=lambda t: index[id(t)], reverse=True):
            queue.appendleft(t)
        self.reruns += len(mine)
        if actor in self.actors:
            self.actors.remove(actor)
        del load[actor]
        try:
            self.ray.kill(actor, no_restart=True)
        except Exception:
            pass
        fresh = self._new_actor()
        self.actors.append(fresh)
        load[fresh] = 0
