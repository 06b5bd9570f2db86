"""A Rich progress bar for experiment runs (stderr; disabled by --quiet or when not a terminal)."""

from __future__ import annotations

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from ..arms import ArmConfig
from .common import err, say


class RichProgress:
    """Adapts the experiments' progress protocol to a Rich progress bar."""

    def __init__(self, quiet: bool):
        self.bar = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
            TextColumn("{task.fields[arm]}", markup=False), console=err, disable=quiet or not err.is_terminal, transient=False,
        )
        self.task = None
        self.quiet = quiet
        self._start_done = 0

    def __enter__(self):
        self.bar.__enter__()
        return self

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)

    def begin(self, total: int, done: int) -> None:
        self._start_done = done
        self.task = self.bar.add_task("episodes", total=total, completed=done, rate="", arm="")
        if done and not self.quiet:
            say(f"{done} of {total} episodes already stored; running the other {total - done}", console=err)

    def episode(self, arm: ArmConfig) -> None:
        self.bar.advance(self.task)
        t = self.bar.tasks[0]
        elapsed = t.elapsed or 1e-9
        from ..results.report.tables import arm_label  # the report's words: fallback parameters off their defaults too

        self.bar.update(self.task, rate=f"{(t.completed - self._start_done) / elapsed:.2f} ep/s", arm=arm_label(arm))


class StudyProgress(RichProgress):
    """The study's one display: episodes (rate, ETA, arm) and experiments done, with the current experiment."""

    def __init__(self, quiet: bool, remaining: dict[str, int], members: dict[str, list[str]]):
        super().__init__(quiet)
        self.remaining = dict(remaining)  # experiment -> episodes still to run
        self.members = members  # arm config hash -> experiments that use it
        self.exp_task = None

    def begin(self, total: int, done: int) -> None:
        finished = sum(1 for n in self.remaining.values() if n == 0)
        self.exp_task = self.bar.add_task("experiments", total=len(self.remaining), completed=finished, rate="", arm="")
        super().begin(total, done)

    def episode(self, arm: ArmConfig) -> None:
        names = self.members.get(arm.config_hash, [])
        for name in names:
            if self.remaining.get(name, 0) > 0:
                self.remaining[name] -= 1
                if self.remaining[name] == 0:
                    self.bar.advance(self.exp_task)
        now = next((n for n in names if self.remaining.get(n)), names[0] if names else "")
        self.bar.update(self.exp_task, arm=f"now: {now}")
        super().episode(arm)
