"""Shared experiment machinery: settings, validation, resumable recording through one writer."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from ...arms import ArmConfig
from ...errors import InputError, TwotermError
from ..executor import LocalExecutor, SeedTask, WorkerDied, default_workers, group_by_trunk
from ...store import Store, StoreError
from ...store.provenance import Provenance
from ...store.provenance import collect as collect_provenance
from ...workcells.spec import WorkcellSpec, load

#: Stepping paths: ``lean`` computes robosuite's OSC_POSE control law directly on
#: its MjData (about 5x faster; docs/backends.md), ``robosuite`` calls env.step.
#: ``auto`` is lean for state-only policies and robosuite for policies that
#: need camera images. The resolved one is stored with every arm.
BACKENDS = ("auto", "lean", "robosuite")

#: Upper bounds checked before anything is written (docs/commands.md).
MAX_EPISODES = 100_000  # per arm: about a month of simulation on two cores
MAX_HORIZON = 50  # forecast steps; the paper uses 3
MAX_STEPS = 100_000  # control steps per episode: 83 simulated minutes at 20 Hz
WORKERS_PER_CORE = 4
MAX_SEED = 2**63 - 1  # seeds are stored as signed 64-bit integers
MAX_CLUSTER_WORKERS = 10_000  # Ray actors on a cluster
#: Where episodes run (docs/distributed.md): worker processes on this machine, or Ray actors.
EXECUTORS = ("local", "ray")


class ExperimentError(InputError):
    """An experiment was asked for something invalid (the message names the value)."""


class Interrupted(TwotermError):
    """The run was stopped (Ctrl-C, SIGTERM or a worker died); finished episodes are saved; rerun to resume."""


@dataclass(frozen=True)
class Settings:
    """Options every experiment command shares. Lengths in metres."""

    workcells: tuple[str, ...]
    policy: str | None = None  # None: each workcell's own
    episodes: int = 192
    seed_start: int = 0
    workers: int = field(default_factory=default_workers)
    allowance_m: float = 0.020
    horizon: int = 3
    max_steps: int | None = None
    policy_options: tuple = ()  # (key, value) pairs handed to the policy factory
    backend: str = "auto"  # the stepping path: auto, lean or robosuite
    share: bool = True  # simulate each seed's unfiltered prefix once and branch the filtered arms (same results)
    executor: str = "local"  # where episodes run: local worker processes or Ray actors (same results)
    ray_address: str | None = None  # None: a private local Ray with `workers` CPUs; "auto" or host:port: a running cluster

    def validate(self) -> None:
        """Raise ExperimentError (or WorkcellError) for any bad value, before anything is opened."""
        def whole(v) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        if not whole(self.episodes) or not 0 < self.episodes <= MAX_EPISODES:
            raise ExperimentError(f"--episodes must be an integer from 1 to {MAX_EPISODES}, got {self.episodes!r}")
        if self.executor not in EXECUTORS:
            raise ExperimentError(f"--executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.ray_address is not None and self.executor != "ray":
            raise ExperimentError("--ray-address is for --executor ray")
        if self.ray_address is not None and not self.ray_address.strip():
            raise ExperimentError("--ray-address is empty: give auto or HOST:PORT of a running cluster's head")
        if self.executor == "ray":
            from ..ray_executor import import_ray

            import_ray()  # without the extra: exit 2 naming the pip command, before anything is opened
        cores = default_workers()
        if self.executor == "ray" and self.ray_address is not None:
            # Actors across a cluster: this machine's cores do not bound them.
            if not whole(self.workers) or not 0 < self.workers <= MAX_CLUSTER_WORKERS:
                raise ExperimentError(f"--workers must be an integer from 1 to {MAX_CLUSTER_WORKERS} (Ray actors), got {self.workers!r}")
        elif not whole(self.workers) or not 0 < self.workers <= WORKERS_PER_CORE * cores:
            raise ExperimentError(f"--workers must be an integer from 1 to {WORKERS_PER_CORE * cores}"
                                  f" ({WORKERS_PER_CORE} x the {cores} cores this process may use), got {self.workers!r}")
        if not whole(self.seed_start) or self.seed_start < 0:
            raise ExperimentError(f"--seed-start must be an integer >= 0, got {self.seed_start!r}")
        if self.seed_start + self.episodes - 1 > MAX_SEED:
            raise ExperimentError(f"seeds must fit a signed 64-bit integer: --seed-start + --episodes - 1 must be <= {MAX_SEED},"
                                  f" got {self.seed_start + self.episodes - 1}")
        if not isinstance(self.allowance_m, (int, float)) or not math.isfinite(self.allowance_m) or self.allowance_m < 0:
            shown = f"{self.allowance_m * 1000:g}" if isinstance(self.allowance_m, (int, float)) else repr(self.allowance_m)
            raise ExperimentError(f"--allowance must be a finite number >= 0 mm, got {shown}")
        if not whole(self.horizon) or not 1 <= self.horizon <= MAX_HORIZON:
            raise ExperimentError(f"--horizon must be an integer from 1 to {MAX_HORIZON}, got {self.horizon!r}")
        if self.max_steps is not None and (not whole(self.max_steps) or not 1 <= self.max_steps <= MAX_STEPS):
            raise ExperimentError(f"--max-steps must be an integer from 1 to {MAX_STEPS}, got {self.max_steps!r}")
        if not self.workcells:
            raise ExperimentError("at least one --workcell is needed")
        if self.backend not in BACKENDS:
            raise ExperimentError(f"--backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        from ...policies.base import PolicyError
        from ...policies.registry import make_policy_check, resolve
        from ...workcells.spec import WorkcellError

        specs = self.specs()  # raises WorkcellError naming the file and field
        for spec in specs:
            try:
                resolve(spec.policy)  # a workcell file names its own policy: say which file
            except PolicyError as exc:
                raise WorkcellError(f"{spec.source}: field 'policy': {exc}") from None
        for spec in specs:  # the workcell decides which shipped checkpoint a plain `bc` means
            make_policy_check(self.policy_for(spec), dict(self.policy_options), spec)  # refuses before any episode starts

    def specs(self) -> list[WorkcellSpec]:
        """Return the resolved workcells; two different ones under one name are an error."""
        specs, by_name = [], {}
        for w in self.workcells:
            spec = load(w)
            other = by_name.setdefault(spec.name, spec)
            if other.digest != spec.digest:
                raise ExperimentError(f"two different workcells are both named {spec.name!r} ({other.source} and "
                                      f"{spec.source}); give one of them another name")
            if other is spec:
                specs.append(spec)
        return specs

    @property
    def seeds(self) -> range:
        return range(self.seed_start, self.seed_start + self.episodes)

    def policy_for(self, spec: WorkcellSpec) -> str:
        return self.policy or spec.policy

    def backend_for(self, policy: str) -> str:
        """Return the stepping path for ``policy``: the one asked for, or lean unless the policy needs images."""
        from ...policies.registry import needs_image

        if self.backend == "auto":
            return "robosuite" if needs_image(policy) else "lean"
        if self.backend == "lean" and needs_image(policy):
            raise ExperimentError(f"--backend lean is state-only; policy {policy!r} needs camera images (use robosuite)")
        return self.backend

    def max_steps_for(self, spec: WorkcellSpec) -> int:
        """Return the effective step cap: the workcell's own, lowered by --max-steps."""
        return spec.max_steps if self.max_steps is None else min(self.max_steps, spec.max_steps)


class Progress(Protocol):
    """What an experiment reports while it runs (the CLI draws a progress bar from it)."""

    def begin(self, total: int, done: int) -> None: ...

    def episode(self, arm: ArmConfig) -> None: ...


@dataclass
class RunResult:
    """What a command ran: its run id, its arms (config and id), and how many episodes it added.

    ``skipped`` counts episodes this run finished that another writer (a
    command running at the same time on a shared arm) had stored first.
    """

    run_id: int
    arms: list[tuple[int, ArmConfig]]
    added: int
    errors: int
    skipped: int = 0


def plan_tasks(arms: list[ArmConfig], done: dict[str, set[int]], settings: Settings,
               seeds: dict[str, range] | None = None) -> list[SeedTask]:
    """Return the seed tasks for every (arm, seed) not in ``done`` (config hash -> stored seeds).

    Each arm runs ``seeds[its hash]`` (default: the settings' seeds). Arms that
    share an unfiltered episode go in one task per seed, so the trunk is
    simulated once for all of them, across experiments too.
    """
    tasks = []
    for group in group_by_trunk(arms):
        wanted = {a.config_hash: (seeds or {}).get(a.config_hash, settings.seeds) for a in group}
        for s in sorted(set().union(*(set(r) for r in wanted.values()))):
            todo = tuple(a for a in group if s in wanted[a.config_hash] and s not in done.get(a.config_hash, ()))
            if todo:
                tasks.append(SeedTask(s, todo, settings.policy_options, settings.share))
    return tasks


def make_executor(settings: Settings):
    """Return the executor the settings ask for (both offer ``run(tasks)`` yielding records as they finish)."""
    if settings.executor == "ray":
        from ..ray_executor import RayExecutor

        return RayExecutor(settings.workers, settings.ray_address)
    return LocalExecutor(settings.workers)


def run_arms(store: Store, command: str, argv: list[str], arms: list[ArmConfig], settings: Settings,
             progress: Progress | None = None, seeds: dict[str, range] | None = None,
             provenance: Provenance | None = None) -> RunResult:
    """Run every (arm, seed) not yet stored ok and record each as it finishes; return the run.

    Each arm runs ``seeds[its config hash]`` if given, else the settings'
    seeds. Resuming is implicit: seeds already stored with status ok are
    skipped, so the same command run again completes exactly the missing episodes.
    The run row records ``provenance`` (default: this machine's, with the
    settings' executor and workers); a resumed run is a run of its own, so the
    episodes it adds carry where and with what they were computed.
    """
    store.check_workcell_names(arms)
    run_id = store.start_run(command, argv, provenance or collect_provenance(settings.executor, settings.workers))
    ids = [(store.arm_id(a), a) for a in arms]
    arm_of = {a.config_hash: i for i, a in ids}
    done = {a.config_hash: store.done_seeds(i) for i, a in ids}
    tasks = plan_tasks(arms, done, settings, seeds)
    total = sum(len((seeds or {}).get(a.config_hash, settings.seeds)) for a in arms)
    if progress:
        progress.begin(total, total - sum(len(t.arms) for t in tasks))
    added = errors = skipped = 0
    status = "failed"
    try:
        for _task, arm, res in make_executor(settings).run(tasks):
            if store.record(run_id, arm_of[arm.config_hash], res.record):
                added += 1
                errors += res.record.status != "ok"
            else:
                skipped += 1
            if progress:
                progress.episode(arm)
        status = "finished"
    except WorkerDied:
        status = "interrupted"
        raise Interrupted(f"a worker died; {added} finished episodes are saved; run the same command again to resume") from None
    except KeyboardInterrupt:
        # Ctrl-C, or SIGTERM where the caller turns it into KeyboardInterrupt (the CLI does).
        status = "interrupted"
        raise Interrupted(f"stopped; {added} finished episodes are saved; run the same command again to resume") from None
    except StoreError as exc:
        # A full disk, a lost file: say what survived.
        raise type(exc)(f"{exc}; the {added} episodes finished before it are saved") from None
    finally:
        try:
            store.finish_run(run_id, status)
        except StoreError:
            # A full disk or a vanished file: the error that stopped the run
            # says more; the run row stays 'running' until the next command
            # finds its process gone and marks it interrupted.
            if status == "finished":
                raise
    return RunResult(run_id, ids, added, errors, skipped)
