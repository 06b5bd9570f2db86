"""twoterm study: run a protocol of experiments (or the paper's) as one resumable run, then write the report."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import err, error_line, handles_errors, out, rich_table, say
from .experiments import ExperimentOptions, _opt, _sigterm_as_interrupt, experiment_options
from .progress import StudyProgress

# --policy is the policy of every experiment that does not name its own (`--policy bc`: the learned clones).
_FROM_PROTOCOL = ("workcell", "episodes", "allowance", "unnorm_key", "instruction", "trust_remote_code", "center_crop")


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"


@handles_errors
@experiment_options(exclude=_FROM_PROTOCOL)
def study(protocol: Annotated[str, typer.Argument(metavar="PROTOCOL", help="A protocol TOML file, or a built-in one: paper, paper-libero (the LIBERO workcells).")],
          episodes: Annotated[Optional[int], _opt("--episodes", "-n", metavar="N", show_default="each experiment's own",
                                                  help="Override every experiment's episode count (e.g. 32 for a quick look).")] = None,
          dry_run: Annotated[bool, _opt("--dry-run", help="Print the plan and a wall-time estimate; run nothing.")] = False,
          estimate: Annotated[bool, _opt("--estimate/--no-estimate", help="With --dry-run: time a short sample to estimate the wall time.")] = True,
          out_dir: Annotated[Path, _opt("--out", metavar="DIR", help="Where the report goes at the end.")] = Path("report"),
          opts: ExperimentOptions = None) -> None:
    """Run a study: every experiment of a protocol, validated first, as one resumable run; then the report.

    Arms two experiments share (the same configuration on the same seeds)
    run once; Ctrl-C saves what finished and the same command resumes.
    """
    # Imported here, not at the top: the CLI imports this module for --help (docs/architecture.md).
    from ..running import experiments as ex
    from ..results.report import build_report, load_arms
    from ..results.report.claims import claims_report, protocol_claims
    from ..results.report.drill import episode_drill
    from ..results.report.files import prepare_dir, write_report
    from ..results.report.provenance import report_provenance
    from ..store import open_store

    proto = ex.load_protocol(protocol)
    claims_set = protocol_claims(proto.claims, proto.claims_scenes, proto.source)  # refused before anything runs
    plan = ex.plan_study(proto, opts.settings(), episodes)
    if dry_run:
        _print_plan(plan)
        if estimate:
            say("timing a short sample...", console=err)
            est = ex.estimate(plan)
            say(f"estimated wall time on this machine: {_minutes(est.seconds)} with {plan.settings.workers} worker(s) "
                f"({est.per_arm_episode_s:.3f} s per arm-episode with prefix sharing, from one seed of each trunk group: "
                f"{est.sample_arm_episodes} arm-episodes in {est.sample_seconds:.1f} s; storing and the report not counted)")
        return
    prepare_dir(out_dir)  # a wrong --out is refused before hours of simulation
    store = open_store(opts.db)
    remaining = _remaining(store, plan)
    with _sigterm_as_interrupt() as seen:
        try:
            with StudyProgress(opts.quiet, remaining, plan.members) as prog:
                result = ex.run_study(store, plan, sys.argv[1:], prog)
        except ex.Interrupted as exc:
            error_line(str(exc), "interrupted:", "yellow")
            raise typer.Exit(128 + (signal.SIGTERM if seen["sigterm"] else signal.SIGINT)) from None
    arms = load_arms(store, arm_ids=[i for i, _ in result.arms])
    allowance = proto.experiments[0].allowance_mm / 1000.0 if proto.experiments else 0.020
    tables = build_report(arms, allowance)
    # The paper's findings (the protocol's [claims], in its scenes) checked, per policy group: the study's last word.
    claims = claims_report(arms, claims_set, proto.claims_scenes)
    for t in [*tables, *claims]:
        out.print(rich_table(t))
    write_report(out_dir, tables, arms, allowance, source=f"twoterm study {protocol} (run {result.run_id})", claims=claims,
                 provenance=report_provenance(store, [a.id for a in arms]), episodes=episode_drill(store, arms, allowance))
    if result.errors:
        error_line(f"{result.errors} episode(s) ended with a simulation error; the tables count them", "note:", "yellow")
    say(f"results: {store.display_url} (run {result.run_id}; {result.added} episodes added)")
    say(f"report: {out_dir}/ ; query: twoterm sql --db {opts.db or 'twoterm.db'} \"SELECT * FROM arm_summary\"")


def _remaining(store, plan: ex.StudyPlan) -> dict[str, int]:
    left = {e.name: 0 for e, _ in plan.plans}
    for a in plan.arms:
        done = store.done_seeds(store.arm_id(a))
        todo = sum(1 for s in plan.seeds[a.config_hash] if s not in done)
        for name in plan.members[a.config_hash]:
            left[name] += todo
    return left


def _policies(arms) -> str:
    """Return the arms' policies, a checkpoint policy with the file it resolved to (`bc` means one per task)."""
    from ..policies.registry import resolve
    from ..workcells.spec import WorkcellSpec

    names = []
    for a in arms:
        entry, path = resolve(a.policy, WorkcellSpec.from_data(a.workcell_spec))
        names.append(f"{a.policy} ({Path(path).name})" if path and ":" not in a.policy else a.policy)
    return ", ".join(dict.fromkeys(names))


def _print_plan(plan: ex.StudyPlan) -> None:
    from rich.table import Table
    from rich.text import Text

    t = Table(title=Text(f"study {plan.protocol.name}: {len(plan.plans)} experiments"), show_lines=False)
    for c in ("experiment", "kind", "reproduces", "workcells", "policy", "arms", "episodes"):
        t.add_column(c)
    for e, p in plan.plans:
        t.add_row(*(Text(str(v)) for v in (e.name, e.kind, e.title, ", ".join(e.workcells), _policies(p.arms), len(p.arms),
                                          len(p.arms) * p.settings.episodes)))
    out.print(t)
    shared = plan.shared_arms()
    naive = sum(len(p.arms) * p.settings.episodes for _, p in plan.plans)
    say(f"{len(plan.arms)} distinct arms, {plan.episodes} episodes ({naive - plan.episodes} fewer than running each "
        f"experiment alone: {len(shared)} arms are shared between experiments and run once)")
    for a in shared:
        say(f"  shared: {a.workcell}: {a.label()} <- {', '.join(plan.members[a.config_hash])}")
