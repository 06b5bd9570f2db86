"""Shared experiment machinery: settings, validation, resumable recording through one writer."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from ..arms import ArmConfig
from ..executor import EpisodeTask, LocalExecutor, WorkerDied, default_workers
from ..store import Store
from ..workcells.spec import WorkcellSpec, load

BACKENDS = ("robosuite",)


class ExperimentError(ValueError):
    """An experiment was asked for something invalid (the message names the value)."""


class Interrupted(Exception):
    """The run was stopped (Ctrl-C or a worker died); finished episodes are saved; rerun to resume."""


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
    backend: str = "robosuite"  # the stepping path

    def validate(self) -> None:
        """Raise ExperimentError (or WorkcellError) for any bad value, before anything is opened."""
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes <= 0:
            raise ExperimentError(f"--episodes must be a positive integer, got {self.episodes!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers <= 0:
            raise ExperimentError(f"--workers must be a positive integer, got {self.workers!r}")
        if not isinstance(self.seed_start, int) or self.seed_start < 0:
            raise ExperimentError(f"--seed-start must be an integer >= 0, got {self.seed_start!r}")
        if not math.isfinite(self.allowance_m) or self.allowance_m < 0:
            raise ExperimentError(f"--allowance must be >= 0 mm, got {self.allowance_m * 1000:g}")
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ExperimentError(f"--horizon must be an integer >= 1, got {self.horizon!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ExperimentError(f"--max-steps must be >= 1, got {self.max_steps!r}")
        if not self.workcells:
            raise ExperimentError("at least one --workcell is needed")
        if self.backend not in BACKENDS:
            raise ExperimentError(f"--backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        from ..policies.base import make_policy_check

        specs = self.specs()  # raises WorkcellError naming the file and field
        for policy in {self.policy_for(s) for s in specs}:
            make_policy_check(policy, dict(self.policy_options))  # refuses before any episode starts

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

    def max_steps_for(self, spec: WorkcellSpec) -> int:
        """Return the effective step cap: the workcell's own, lowered by --max-steps."""
        return spec.max_steps if self.max_steps is None else min(self.max_steps, spec.max_steps)


class Progress(Protocol):
    """What an experiment reports while it runs (the CLI draws a progress bar from it)."""

    def begin(self, total: int, done: int) -> None: ...

    def episode(self, arm: ArmConfig) -> None: ...


@dataclass
class RunResult:
    """What a command ran: its run id, its arms (config and id), and how many episodes it added."""

    run_id: int
    arms: list[tuple[int, ArmConfig]]
    added: int
    errors: int
    settings: Settings


def run_arms(store: Store, command: str, argv: list[str], arms: list[ArmConfig], settings: Settings,
             progress: Progress | None = None, occupancy: tuple = ()) -> RunResult:
    """Run every (arm, seed) not yet stored ok and record each as it finishes; return the run.

    Resuming is implicit: seeds already stored with status ok are skipped, so
    the same command run again completes exactly the missing episodes.
    """
    run_id = store.start_run(command, argv)
    ids = [(store.arm_id(a), a) for a in arms]
    arm_of = {a.config_hash: i for i, a in ids}
    tasks: list[EpisodeTask] = []
    total = 0
    for arm_id, arm in ids:
        done = store.done_seeds(arm_id)
        total += len(settings.seeds)
        tasks += [EpisodeTask(arm, s, settings.policy_options, occupancy) for s in settings.seeds if s not in done]
    if progress:
        progress.begin(total, total - len(tasks))
    added = errors = 0
    status = "failed"
    try:
        for task, res in LocalExecutor(settings.workers).run(tasks):
            added += store.record(run_id, arm_of[task.arm.config_hash], res.record)
            errors += res.record.status != "ok"
            if progress:
                progress.episode(task.arm)
        status = "finished"
    except WorkerDied:
        status = "interrupted"
        raise Interrupted(f"a worker process died; {added} finished episodes are saved; run the same command again to resume") from None
    except KeyboardInterrupt:
        status = "interrupted"
        raise Interrupted(f"stopped; {added} finished episodes are saved; run the same command again to resume") from None
    finally:
        store.finish_run(run_id, status)
    return RunResult(run_id, ids, added, errors, settings)
